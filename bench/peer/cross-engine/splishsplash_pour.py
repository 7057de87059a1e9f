#!/usr/bin/env python3
"""Simulate one pour request with SPlisHSPlasH (PyPI ``pysplishsplash`` 2.19, DFSPH).

Usage::

    python splishsplash_pour.py REQUEST_DIR OUT_DIR [--threads N] [--crop-margin M] [--keep-seeding]

REQUEST_DIR holds ``request.json`` plus the files it names (``fluid.xyz``, one OBJ and,
optionally, one poses CSV per body); the format is the one written by
``liquids_sim::foreign::write_request`` (crates/liquids-sim/src/foreign.rs). World frame is
z up, metres. OUT_DIR receives ``ply/000000.ply`` ... (binary little-endian, float x y z vx vy
vz per particle, same particles in the same order in every frame) and, written last,
``solver.json`` (plus ``splishsplash.log``, the solver's own log). Everything is first written
under ``OUT_DIR/tmp-*`` and renamed at the end, so a run that fails or is killed never leaves a
finished-looking ``ply/`` or ``solver.json``. Progress goes to stderr; any failure exits
non-zero with a one-line reason.

What the script does with SPlisHSPlasH (every choice below is also recorded in solver.json):

* Method: DFSPH (``simulationMethod`` 4), adaptive CFL steps (factor 0.5, at most
  5 ms * sqrt(r / 2.5 cm), i.e. 1.4 ms at r = 2 mm, and never below the CFL step of a 4 m/s
  particle, 0.2 ms at r = 2 mm, so that a few ejected droplets cannot stall the run). Output
  frame k is the state at t = settle + k / fps, interpolated linearly between the two solver
  steps around that time.
* Boundaries: Akinci et al. 2012 boundary particles (``boundaryHandlingMethod`` 0), each mesh
  surface-sampled by SPlisHSPlasH in its local frame (regular triangle sampling). A thin wall
  is sampled on its inner and its outer surface. Volume maps (Bender 2019) were rejected: the
  map spans the body's box plus 8 support radii on every side and would need cells finer than
  the 3-5 mm walls, millions of cells per container.
* Kinematic bodies: a body whose poses change is an *animated* static rigid body
  (``StaticRigidBody`` with ``isAnimated``). Before every solver step the script sets its pose
  at the step's start time (translation lerped, rotation slerped between output frames) and
  the linear and angular velocity of the current frame interval, then calls
  ``SimulatorBase.updateBoundaryParticles`` so the boundary particles sit at that pose with
  velocity ``omega x (x - origin) + v`` for the pressure solve. During the settle every body
  is at its frame-0 pose, at rest. Bodies whose poses never change (and ``poses: null``, the
  identity) are plain static boundaries. The table (the static body named "table") is cut
  8 radii below its top (its underside costs neighbour-search time and is never reached);
  ``--crop-margin M`` also cuts it sideways to the region of the fluid and the other bodies
  widened by M metres (faster; liquid that runs further falls off the cut edge).
* Initial positions: an Akinci boundary layer acts like a slab about 1.5 particle radii thick
  on each side of the surface, so SPlisHSPlasH holds fewer particles below a given level than
  an exact-wall solver; the request's seeding (the cavity filled at spacing 2r up to the walls)
  starts 40-80 % over rest density along the walls and DFSPH answers with a blast. By default
  the request's particles are therefore re-seeded: the same N on a cubic lattice of spacing 2r,
  at least 1.5 r from every wall, filled like water from the bottom of the region the request's
  fluid occupies (the liquid level comes out higher than the request's). ``--keep-seeding``
  keeps the request's positions (only particles inside or within 1 r of a wall are moved out).
  Then a relaxation, before simulated time starts: steps at the frame-0 poses after each of
  which displacements are clamped to 0.1 r and velocities zeroed, until no particle moves more
  than 0.02 r in a step; then the clock is reset to 0 and the settle starts from rest.
* Viscosity: the request's ``viscosity`` is SPlisHSPlasH's XSPH fluid coefficient (its
  dimensionless velocity filter; boundary coefficient 0); the physical viscosity method is off
  (SPlisHSPlasH's "Standard" coefficient is a kinematic viscosity in m^2/s, for which 0.01
  would be honey). Surface tension: Akinci et al. 2013 with the request's coefficient (its
  boundary adhesion left at SPlisHSPlasH's default 0.01); 0 turns the method off.
* Particles: SPlisHSPlasH deletes no fluid particle here (no emitters, no domain bounds). Its
  z-sort reorders them internally; the output keeps the request's order through the particle
  ``id`` field. A particle that falls below the kill plane (5 cm below the lowest point of
  every body, i.e. off the table's edge) is held there at rest so that it cannot shrink the
  time step forever; a particle that becomes non-finite keeps its last finite position with
  zero velocity. Both are counted in solver.json; N never changes.
* Nothing is written outside OUT_DIR: the scene, the fluid samples (a Houdini .geo file) and
  SPlisHSPlasH's output directory live in ``OUT_DIR/tmp-work`` (removed on success); sample and
  map caches are off; no exporters; no GUI. SPlisHSPlasH's console log goes to stderr (fd 1 is
  pointed at fd 2 before the import).
* SPlisHSPlasH 2.19 does not keep the scene's body order (animated bodies come last), so each
  boundary model is matched to its body by comparing its world-space mesh vertices.

Environment quirk (handled here): importing ``pysplishsplash`` segfaults in
``__glDispatchInit`` because the wheel's bundled ``libGLdispatch`` clashes with the system
``libGLX``. Preloading the system library fixes it, so if
``/lib/x86_64-linux-gnu/libGLdispatch.so.0`` exists and is not already in ``LD_PRELOAD``, the
script re-executes itself (``os.execve``) with it prepended to ``LD_PRELOAD`` before importing
``pysplishsplash``. ``--threads N`` sets ``OMP_NUM_THREADS`` before the import (OpenMP reads it
when the library loads). On a machine whose cores are busy with other work use ``--threads 1``:
libgomp's spinning barriers make an oversubscribed run many times slower (measured: 2 threads
beside one other busy process on 2 cores ran about 15x slower than 1 thread).
"""

import argparse
import json
import math
import os
import shutil
import sys
import time

GLDISPATCH = "/lib/x86_64-linux-gnu/libGLdispatch.so.0"
REEXEC_MARK = "SPLISHSPLASH_POUR_REEXEC"

# Solver settings that are not part of the request (recorded in solver.json).
CFL_FACTOR = 0.5
CFL_FLOOR_SPEED = 4.0         # m/s; the step never drops below the CFL step of a particle this fast
MAX_DT_AT_R_0025 = 0.005      # s; SPlisHSPlasH's usual cap for 2.5 cm particles, scaled by sqrt(r)
DFSPH_MAX_ERROR_PCT = 0.05    # mean density error tolerance (%), SPlisHSPlasH default 0.01
DFSPH_MAX_ERROR_V_PCT = 0.5   # divergence error tolerance (%), SPlisHSPlasH default 0.1
DFSPH_MAX_ITER = 100
SAMPLING_MODE = 1             # boundary surface sampling: 1 regular triangle, 0 Poisson disk
SURFACE_TENSION_METHOD = "Akinci et al. 2013"
POSE_EPS = 1.0e-7
RESEED_CLEARANCE = 1.5        # particle radii between a re-seeded particle and every wall
RELAX_MAX_MOVE = 0.1          # particle radii a particle may move per relaxation step
RELAX_TOL = 0.02              # particle radii: relaxed when no particle moves more in a step
RELAX_MAX_STEPS = 600
TIME_TOL = 1.0e-5             # s; SPlisHSPlasH keeps time in float32, a frame is "reached" this close


class Failure(Exception):
    pass


def log(msg):
    sys.stderr.write("[splishsplash_pour] %s\n" % msg)
    sys.stderr.flush()


def parse_args(argv):
    ap = argparse.ArgumentParser(description="Simulate a pour request with SPlisHSPlasH (DFSPH).")
    ap.add_argument("request_dir")
    ap.add_argument("out_dir")
    ap.add_argument("--threads", type=int, default=None,
                    help="OpenMP threads (OMP_NUM_THREADS); default: OpenMP's own default")
    ap.add_argument("--crop-margin", type=float, default=-1.0, metavar="M",
                    help="also crop the table sideways to the box around the fluid and the "
                         "other bodies over all frames, widened by M metres (default: off)")
    ap.add_argument("--keep-seeding", action="store_true",
                    help="keep the request's particle positions instead of re-seeding them "
                         "(may blow up: see the docstring)")
    args = ap.parse_args(argv)
    if args.threads is not None and args.threads < 1:
        ap.error("--threads must be >= 1")
    return args


def prepare_process(args):
    """Sets OMP_NUM_THREADS and re-executes with the system libGLdispatch preloaded."""
    if args.threads is not None:
        os.environ["OMP_NUM_THREADS"] = str(args.threads)
    preload = os.environ.get("LD_PRELOAD", "")
    if os.path.exists(GLDISPATCH) and GLDISPATCH not in preload.replace(":", " ").split():
        if os.environ.get(REEXEC_MARK) == "1":
            raise Failure("re-exec with LD_PRELOAD=%s did not take effect" % GLDISPATCH)
        env = dict(os.environ)
        env["LD_PRELOAD"] = GLDISPATCH + ((" " + preload) if preload else "")
        env[REEXEC_MARK] = "1"
        sys.stderr.flush()
        os.execve(sys.executable, [sys.executable] + sys.argv, env)


# ----------------------------------------------------------------------------- inputs

def read_request(req_dir):
    path = os.path.join(req_dir, "request.json")
    try:
        with open(path) as fh:
            req = json.load(fh)
    except (OSError, ValueError) as e:
        raise Failure("cannot read %s: %s" % (path, e))
    for key in ("fps", "frames", "settle_seconds", "particle_radius_m", "density_kg_m3",
                "viscosity", "surface_tension", "gravity", "fluid", "bodies"):
        if key not in req:
            raise Failure("request.json lacks %r" % key)
    if not (req["fps"] > 0):
        raise Failure("fps must be > 0")
    if int(req["frames"]) != req["frames"] or req["frames"] < 1:
        raise Failure("frames must be a positive integer")
    if req["settle_seconds"] < 0:
        raise Failure("settle_seconds must be >= 0")
    if not (req["particle_radius_m"] > 0):
        raise Failure("particle_radius_m must be > 0")
    if len(req["gravity"]) != 3:
        raise Failure("gravity must have 3 components")
    names = [b.get("name") for b in req["bodies"]]
    if len(set(names)) != len(names):
        raise Failure("body names must be unique")
    return req


def read_xyz(path, np):
    try:
        pts = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except (OSError, ValueError) as e:
        raise Failure("cannot read fluid %s: %s" % (path, e))
    if pts.ndim != 2 or pts.shape[1] < 3 or pts.shape[0] == 0:
        raise Failure("fluid %s: expected lines of 'x y z'" % path)
    pts = pts[:, :3]
    if not np.all(np.isfinite(pts)):
        raise Failure("fluid %s has non-finite coordinates" % path)
    return pts


def read_obj(path):
    """Vertices and triangles of an OBJ (v / f lines; polygons are fan-triangulated)."""
    verts, tris = [], []
    try:
        with open(path) as fh:
            for line in fh:
                parts = line.split()
                if not parts:
                    continue
                if parts[0] == "v":
                    verts.append(tuple(float(c) for c in parts[1:4]))
                elif parts[0] == "f":
                    idx = []
                    for p in parts[1:]:
                        i = int(p.split("/")[0])
                        idx.append(i - 1 if i > 0 else len(verts) + i)
                    for j in range(1, len(idx) - 1):
                        tris.append((idx[0], idx[j], idx[j + 1]))
    except (OSError, ValueError) as e:
        raise Failure("cannot read mesh %s: %s" % (path, e))
    if not verts or not tris:
        raise Failure("mesh %s has no triangles" % path)
    for t in tris:
        for i in t:
            if not 0 <= i < len(verts):
                raise Failure("mesh %s: face index out of range" % path)
    return verts, tris


def signed_volume(W, tris):
    v = 0.0
    for a, b, c in tris:
        pa, pb, pc = W[a], W[b], W[c]
        v += (pa[0] * (pb[1] * pc[2] - pb[2] * pc[1]) - pa[1] * (pb[0] * pc[2] - pb[2] * pc[0])
              + pa[2] * (pb[0] * pc[1] - pb[1] * pc[0]))
    return v / 6.0


def write_obj(path, verts, tris):
    with open(path, "w") as fh:
        for v in verts:
            fh.write("v %.9g %.9g %.9g\n" % v)
        for t in tris:
            fh.write("f %d %d %d\n" % (t[0] + 1, t[1] + 1, t[2] + 1))


def read_poses(path, frames, np):
    """(frames, 7) array of tx ty tz qx qy qz qw, quaternions normalised and sign-continuous."""
    try:
        with open(path) as fh:
            lines = [l.strip() for l in fh if l.strip()]
    except OSError as e:
        raise Failure("cannot read poses %s: %s" % (path, e))
    header = [c.strip() for c in lines[0].split(",")]
    want = ["frame", "tx", "ty", "tz", "qx", "qy", "qz", "qw"]
    if header != want:
        raise Failure("poses %s: header must be %s" % (path, ",".join(want)))
    rows = {}
    for l in lines[1:]:
        c = l.split(",")
        if len(c) != 8:
            raise Failure("poses %s: bad row %r" % (path, l))
        rows[int(c[0])] = [float(x) for x in c[1:]]
    missing = [k for k in range(frames) if k not in rows]
    if missing:
        raise Failure("poses %s: no row for frame(s) %s..." % (path, missing[:5]))
    P = np.array([rows[k] for k in range(frames)], dtype=np.float64)
    if not np.all(np.isfinite(P)):
        raise Failure("poses %s: non-finite values" % path)
    n = np.linalg.norm(P[:, 3:], axis=1)
    if np.any(n < 1e-9):
        raise Failure("poses %s: zero quaternion" % path)
    P[:, 3:] /= n[:, None]
    for k in range(1, frames):
        if np.dot(P[k, 3:], P[k - 1, 3:]) < 0:
            P[k, 3:] *= -1
    return P


# ----------------------------------------------------------------------------- quaternions (x, y, z, w)

def q_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def q_conj(q):
    return (-q[0], -q[1], -q[2], q[3])


def q_log(q):
    """Rotation vector (axis * angle) of a unit quaternion."""
    x, y, z, w = q
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2 * x, 2 * y, 2 * z)
    ang = 2.0 * math.atan2(s, w)
    return (x / s * ang, y / s * ang, z / s * ang)


def q_exp(r):
    ang = math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
    if ang < 1e-12:
        q = (0.5 * r[0], 0.5 * r[1], 0.5 * r[2], 1.0)
    else:
        s = math.sin(0.5 * ang) / ang
        q = (r[0] * s, r[1] * s, r[2] * s, math.cos(0.5 * ang))
    n = math.sqrt(sum(c * c for c in q))
    return tuple(c / n for c in q)


def q_axis_angle(q):
    r = q_log(q)
    ang = math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
    if ang < 1e-12:
        return (1.0, 0.0, 0.0), 0.0
    return (r[0] / ang, r[1] / ang, r[2] / ang), ang


def rotate(q, V, np):
    """R(q) V for an (n, 3) array V and a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return V @ R.T


def closest_on_triangles(p, A, B, C, np):
    """Closest points to p on the triangles (A[i], B[i], C[i]) (Ericson, Real-Time Collision
    Detection 5.1.5), vectorised over the triangles."""
    ab, ac, ap = B - A, C - A, p - A
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - B
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - C
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    denom = va + vb + vc
    denom = np.where(np.abs(denom) < 1e-30, 1e-30, denom)
    v = vb / denom
    w = vc / denom
    out = A + ab * v[:, None] + ac * w[:, None]          # inside the face
    # edges and vertices, in reverse priority so that the checks that must win come last
    with np.errstate(divide="ignore", invalid="ignore"):
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        out[m] = (B + (C - B) * t_bc[:, None])[m]
        t_ac = d2 / (d2 - d6)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        out[m] = (A + ac * t_ac[:, None])[m]
        t_ab = d1 / (d1 - d3)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        out[m] = (A + ab * t_ab[:, None])[m]
    m = (d6 >= 0) & (d5 <= d6)
    out[m] = C[m]
    m = (d3 >= 0) & (d4 <= d3)
    out[m] = B[m]
    m = (d1 <= 0) & (d2 <= 0)
    out[m] = A[m]
    return out


def winding_number(p, A, B, C, np):
    a, b, c = A - p, B - p, C - p
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    num = (a * np.cross(b, c)).sum(1)
    den = la * lb * lc + (a * b).sum(1) * lc + (b * c).sum(1) * la + (c * a).sum(1) * lb
    return float(np.arctan2(num, den).sum() / (2.0 * math.pi))


class Walls:
    """One closed, outward-oriented world-space mesh, binned on a grid for distance queries."""

    def __init__(self, W, tris, reach, np):
        self.np = np
        T = np.asarray(tris, dtype=np.int64)
        self.A, self.B, self.C = W[T[:, 0]], W[T[:, 1]], W[T[:, 2]]
        self.lo = W.min(axis=0) - reach
        self.hi = W.max(axis=0) + reach
        self.cell = max(reach, 1e-4)
        tlo = np.floor((np.minimum(np.minimum(self.A, self.B), self.C) - reach - self.lo)
                       / self.cell).astype(np.int64)
        thi = np.floor((np.maximum(np.maximum(self.A, self.B), self.C) + reach - self.lo)
                       / self.cell).astype(np.int64)
        self.grid = {}
        for i in range(len(T)):
            for x in range(tlo[i, 0], thi[i, 0] + 1):
                for y in range(tlo[i, 1], thi[i, 1] + 1):
                    for z in range(tlo[i, 2], thi[i, 2] + 1):
                        self.grid.setdefault((x, y, z), []).append(i)
        self.grid = {k: np.asarray(v) for k, v in self.grid.items()}

    def distance_below(self, p, dist):
        """Whether p lies closer than dist (<= reach) to the surface."""
        np = self.np
        key = tuple(np.floor((p - self.lo) / self.cell).astype(np.int64))
        cand = self.grid.get(key)
        if cand is None:
            return False
        cp = closest_on_triangles(p, self.A[cand], self.B[cand], self.C[cand], np)
        return bool(((cp - p) ** 2).sum(1).min() < dist * dist)

    def near(self, pts):
        np = self.np
        return np.nonzero(np.all((pts >= self.lo) & (pts <= self.hi), axis=1))[0]

    def push(self, pts, idx, d_min):
        """Moves the points pts[idx] that lie inside the mesh or closer than d_min (<= reach)
        to its surface out to d_min from it, on the outer side. Returns {index: distance moved}
        and the indices that are within reach of the surface."""
        np = self.np
        moved, close = {}, []
        for k in idx:
            p = pts[k]
            key = tuple(np.floor((p - self.lo) / self.cell).astype(np.int64))
            cand = self.grid.get(key)
            if cand is None:
                continue
            close.append(k)
            cp = closest_on_triangles(p, self.A[cand], self.B[cand], self.C[cand], np)
            d2 = ((cp - p) ** 2).sum(1)
            j = int(np.argmin(d2))
            d = math.sqrt(float(d2[j]))
            if d >= d_min:
                continue
            c = cp[j]
            if d > 1e-9:
                u = (p - c) / d
                if winding_number(p, self.A, self.B, self.C, np) > 0.5:
                    u = -u
            else:
                t = cand[j]
                n = np.cross(self.B[t] - self.A[t], self.C[t] - self.A[t])
                u = n / max(float(np.linalg.norm(n)), 1e-30)
            new = c + u * d_min
            moved[int(k)] = float(np.linalg.norm(new - p))
            pts[k] = new
        return moved, close


def reseed(fluid, walls, radius, np):
    """The same number of particles as a cubic lattice of spacing 2r, every point at least
    RESEED_CLEARANCE radii from every wall, filled like water from the lowest level up
    (priority flood from the request's particles, so a container fills to its level and only
    overflows over its rim), within the box around the request's particles widened by two
    spacings sideways and raised by their height. Returns the new positions (in the request's
    particle order: the k-th lowest request particle gets the k-th lowest point) or None when
    the region cannot hold them all."""
    import heapq
    n = fluid.shape[0]
    d = 2.0 * radius
    clear = RESEED_CLEARANCE * radius
    lo, hi = fluid.min(axis=0), fluid.max(axis=0)
    box_lo = np.array([lo[0] - 2 * d, lo[1] - 2 * d, lo[2] - d])
    box_hi = np.array([hi[0] + 2 * d, hi[1] + 2 * d, hi[2] + max(hi[2] - lo[2], 10 * d)])
    origin = lo.copy()
    valid = {}

    def ok(ijk):
        v = valid.get(ijk)
        if v is None:
            p = origin + d * np.array(ijk, dtype=np.float64)
            v = bool(np.all(p >= box_lo) and np.all(p <= box_hi))
            if v:
                for w in walls:
                    if w.distance_below(p, clear):
                        v = False
                        break
            valid[ijk] = v
        return v

    heap, seen = [], set()
    for p in fluid:
        ijk = tuple(int(c) for c in np.round((p - origin) / d))
        if ijk not in seen and ok(ijk):
            seen.add(ijk)
            z = origin[2] + d * ijk[2]
            heapq.heappush(heap, (z, z, ijk))
    taken, done = [], set()
    while heap and len(taken) < n:
        prio, _z, ijk = heapq.heappop(heap)
        if ijk in done:
            continue
        done.add(ijk)
        taken.append(ijk)
        for dx, dy, dz in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
            nb = (ijk[0] + dx, ijk[1] + dy, ijk[2] + dz)
            if nb in done or not ok(nb):
                continue
            z = origin[2] + d * nb[2]
            heapq.heappush(heap, (max(prio, z), z, nb))
    if len(taken) < n:
        return None
    pts = origin + d * np.array(taken, dtype=np.float64)
    # taken is in filling order (lowest first); hand the points out by height
    order_old = np.lexsort((fluid[:, 1], fluid[:, 0], fluid[:, 2]))
    order_new = np.lexsort((pts[:, 1], pts[:, 0], pts[:, 2]))
    out = np.empty_like(fluid)
    out[order_old] = pts[order_new]
    return out


def clip_polygon(poly, axis, value, keep_above):
    """Sutherland-Hodgman: the part of a convex polygon (list of 3-tuples) on one side of the
    plane x[axis] = value."""
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina = (a[axis] >= value) if keep_above else (a[axis] <= value)
        inb = (b[axis] >= value) if keep_above else (b[axis] <= value)
        if ina:
            out.append(a)
        if ina != inb:
            u = (value - a[axis]) / (b[axis] - a[axis])
            out.append(tuple(a[j] + u * (b[j] - a[j]) for j in range(3)))
    return out


def crop_mesh(verts_world, tris, lo, hi):
    """Triangles of a world-space mesh clipped to the box [lo, hi]; returns (verts, tris)."""
    nv, nt = [], []
    for t in tris:
        poly = [tuple(verts_world[i]) for i in t]
        for axis in range(3):
            if not poly:
                break
            poly = clip_polygon(poly, axis, lo[axis], True)
            if poly:
                poly = clip_polygon(poly, axis, hi[axis], False)
        if len(poly) < 3:
            continue
        base = len(nv)
        nv.extend(poly)
        for j in range(1, len(poly) - 1):
            nt.append((base, base + j, base + j + 1))
    return nv, nt


class Track:
    """Pose of one body as a function of time after the settle."""

    def __init__(self, P, fps):
        self.P = P
        self.fps = fps
        self.n = P.shape[0]
        # per-interval linear and angular (world-frame) velocity
        self.v, self.w, self.dq = [], [], []
        for k in range(self.n - 1):
            t0, t1 = P[k, :3], P[k + 1, :3]
            q0, q1 = tuple(P[k, 3:]), tuple(P[k + 1, 3:])
            rv = q_log(q_mul(q1, q_conj(q0)))
            self.dq.append(rv)
            self.v.append(tuple((t1 - t0) * fps))
            self.w.append(tuple(c * fps for c in rv))
        self.moving = bool(self.n > 1 and (abs(P[1:] - P[:-1]).max() > POSE_EPS))

    def at(self, tau):
        """(translation, quaternion, linear velocity, angular velocity) at tau >= 0 (s)."""
        P = self.P
        if tau <= 0.0 or self.n == 1:
            k, a = 0, 0.0
        else:
            f = tau * self.fps
            k = int(math.floor(f + 1e-6))
            a = f - k
            if a < 0.0:
                a = 0.0
        if k >= self.n - 1:
            return tuple(P[-1, :3]), tuple(P[-1, 3:]), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        t = tuple(P[k, :3] * (1 - a) + P[k + 1, :3] * a)
        q = q_mul(q_exp(tuple(c * a for c in self.dq[k])), tuple(P[k, 3:]))
        return t, q, self.v[k], self.w[k]


# ----------------------------------------------------------------------------- outputs

def write_ply(path, pos, vel, np):
    n = pos.shape[0]
    header = ("ply\nformat binary_little_endian 1.0\n"
              "comment SPlisHSPlasH DFSPH via splishsplash_pour.py, world frame z up, m and m/s\n"
              "element vertex %d\nproperty float x\nproperty float y\nproperty float z\n"
              "property float vx\nproperty float vy\nproperty float vz\nend_header\n" % n)
    data = np.empty((n, 6), dtype="<f4")
    data[:, :3] = pos
    data[:, 3:] = vel
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(data.tobytes())


def write_geo(path, pts):
    """Houdini ASCII .geo (read by SPlisHSPlasH's partio) with position and zero velocity."""
    with open(path, "w") as fh:
        fh.write("PGEOMETRY V5\nNPoints %d NPrims 1\nNPointGroups 0 NPrimGroups 0\n"
                 "NPointAttrib 1 NVertexAttrib 0 NPrimAttrib 1 NAttrib 0\n"
                 "PointAttrib\nvelocity 3 vector 0 0 0\n" % len(pts))
        for p in pts:
            fh.write("%.9g %.9g %.9g 1 (0 0 0)\n" % (p[0], p[1], p[2]))
        fh.write("PrimitiveAttrib\ngenerator 1 index 1 papi\nPart %d" % len(pts))
        fh.write("".join(" %d" % i for i in range(len(pts))))
        fh.write(" [0]\nbeginExtra\nendExtra\n")


# ----------------------------------------------------------------------------- simulation

def run(args):
    t_wall0 = time.time()
    import numpy as np

    req_dir = os.path.abspath(args.request_dir)
    out_dir = os.path.abspath(args.out_dir)
    req = read_request(req_dir)
    fps = float(req["fps"])
    frames = int(req["frames"])
    settle = float(req["settle_seconds"])
    radius = float(req["particle_radius_m"])
    viscosity = float(req["viscosity"])
    surface_tension = float(req["surface_tension"])
    gravity = [float(g) for g in req["gravity"]]

    fluid = read_xyz(os.path.join(req_dir, req["fluid"]), np)
    n_fluid = fluid.shape[0]

    os.makedirs(out_dir, exist_ok=True)
    work = os.path.join(out_dir, "tmp-work")
    ply_tmp = os.path.join(out_dir, "tmp-ply")
    for d in (work, ply_tmp):
        if os.path.exists(d):
            shutil.rmtree(d)
        os.makedirs(d)
    for stale in ("solver.json", "ply", "splishsplash.log", "tmp-solver.json"):
        p = os.path.join(out_dir, stale)
        if os.path.isdir(p):
            shutil.rmtree(p)
        elif os.path.exists(p):
            os.remove(p)

    # bodies
    bodies = []
    for b in req["bodies"]:
        name = b["name"]
        verts, tris = read_obj(os.path.join(req_dir, b["mesh"]))
        mesh_path = os.path.join(work, "body_%d_%s.obj" % (len(bodies), "".join(
            c if c.isalnum() else "_" for c in name)))
        write_obj(mesh_path, verts, tris)
        if b.get("poses"):
            track = Track(read_poses(os.path.join(req_dir, b["poses"]), frames, np), fps)
        else:
            track = Track(np.array([[0, 0, 0, 0, 0, 0, 1.0]]), fps)
        bodies.append({"name": name, "mesh": mesh_path, "track": track, "verts": np.array(verts), "tris": tris,
                       "animated": track.moving, "triangles": len(tris)})
    # Initial positions. Akinci boundary particles sit on the body surfaces and act like a layer
    # some 1.5 particle radii thick on each side of them, so a seeding made for exact walls
    # (particles down to a fraction of a radius from the wall, the request's cavity volume
    # filled at spacing 2r) starts 40-80 % over rest density along the walls; DFSPH answers
    # with a blast that destroys the scene within a few steps. SPlisHSPlasH simply cannot hold
    # that many particles below the request's liquid level. So, by default, the request's
    # particles are re-seeded: the same number, on a cubic lattice of spacing 2r at least
    # RESEED_CLEARANCE radii from every wall, filled like water from the bottom of the region
    # the request's fluid occupies (a container fills up to a level; the liquid level comes
    # out higher than the request's, by the volume the boundary layer takes). --keep-seeding
    # keeps the request's positions instead (only particles inside or within one radius of a
    # wall are moved out to one radius).
    walls = []
    for b in bodies:
        t0, q0 = b["track"].P[0, :3], tuple(b["track"].P[0, 3:])
        W = rotate(q0, b["verts"], np) + t0
        tris = b["tris"]
        if signed_volume(W, tris) < 0:
            tris = [(t[0], t[2], t[1]) for t in tris]
        walls.append(Walls(W, tris, 2.0 * radius, np))
    request_fluid = fluid.copy()
    t_seed = time.time()
    seeding = {"method": "request"}
    new_fluid = None if args.keep_seeding else reseed(fluid, walls, radius, np)
    if new_fluid is not None:
        fluid[:] = new_fluid
        seeding = {"method": "reseeded: cubic lattice 2r, %g r from walls, filled from the bottom"
                   % RESEED_CLEARANCE}
    else:
        if not args.keep_seeding:
            log("warning: cannot re-seed the fluid in its region; keeping the request's seeding")
            seeding["reseed_failed"] = True
        for w in walls:
            w.push(fluid, w.near(fluid), radius)
    mv = np.sqrt(((fluid - request_fluid) ** 2).sum(axis=1))
    seeding.update({"max_move_m": float(mv.max()), "mean_move_m": float(mv.mean()),
                    "request_top_z_m": float(request_fluid[:, 2].max()),
                    "top_z_m": float(fluid[:, 2].max()),
                    "request_bottom_z_m": float(request_fluid[:, 2].min()),
                    "bottom_z_m": float(fluid[:, 2].min()),
                    "wall_time_s": time.time() - t_seed})
    log("initial positions: %s; moved up to %.4g m (mean %.4g m); top %.4f -> %.4f m"
        % (seeding["method"], seeding["max_move_m"], seeding["mean_move_m"],
           seeding["request_top_z_m"], seeding["top_z_m"]))

    # Crop the table. SPlisHSPlasH's neighbour search costs time in proportion to all boundary
    # particles (about 0.2 us per boundary particle per step on this machine), and a table box
    # sampled at 2 mm is mostly faces no fluid particle ever comes near. Always: cut away what
    # lies more than 8 particle radii below the table's top (its underside and most of its
    # sides; liquid reaches them only after falling off the edge, when it is lost anyway). With
    # --crop-margin M >= 0 also sideways: keep only what lies within M of the box around the
    # fluid and the other bodies over all frames. Only the static body named "table" is cropped.
    crop = {"body": "table", "floor": "8 particle radii below the table's top",
            "side_margin_m": args.crop_margin if args.crop_margin >= 0 else None, "cropped": []}
    for i, b in enumerate(bodies):
        if b["animated"] or b["name"] != "table":
            continue
        t0, q0 = b["track"].P[0, :3], tuple(b["track"].P[0, 3:])
        W = rotate(q0, b["verts"], np) + t0
        lo = np.full(3, -1e30)
        hi = np.full(3, 1e30)
        if args.crop_margin >= 0:
            pts = [fluid]
            for j, o in enumerate(bodies):
                if j == i:
                    continue
                for k in (range(o["track"].n) if o["animated"] else [0]):
                    t, q = o["track"].P[k, :3], tuple(o["track"].P[k, 3:])
                    pts.append(rotate(q, o["verts"], np) + t)
            allp = np.vstack(pts)
            lo = allp.min(axis=0) - args.crop_margin
            hi = allp.max(axis=0) + args.crop_margin
        lo[2] = W[:, 2].max() - 8.0 * radius
        if np.all(W.min(axis=0) >= lo) and np.all(W.max(axis=0) <= hi):
            continue
        cv, ct = crop_mesh(W, b["tris"], lo, hi)
        if not ct:
            raise Failure("cropping the table left nothing of it")
        local = rotate(q_conj(q0), np.array(cv, dtype=np.float64).reshape(-1, 3) - t0, np)
        b["verts"], b["tris"] = local, ct
        write_obj(b["mesh"], [tuple(v) for v in local], ct)
        box = [[float(c) if abs(c) < 1e29 else None for c in lo],
               [float(c) if abs(c) < 1e29 else None for c in hi]]
        crop["cropped"].append({"name": b["name"], "box_min": box[0], "box_max": box[1],
                                "triangles_before": b["triangles"], "triangles_after": len(ct)})
        log("cropped %s to the box %s .. %s (%d -> %d triangles)"
            % (b["name"], box[0], box[1], b["triangles"], len(ct)))
    geo_path = os.path.join(work, "fluid.geo")
    write_geo(geo_path, fluid)

    scene_path = os.path.join(work, "scene.json")
    max_dt = MAX_DT_AT_R_0025 * math.sqrt(radius / 0.025)
    # A few isolated particles ejected from an impact (DFSPH with Akinci boundaries and Akinci
    # surface tension does that at 8-12 m/s) would otherwise shrink every step for everyone for
    # seconds; they fly on with a coarser step instead (cflMinTimeStepSize).
    min_dt = min(max_dt, CFL_FACTOR * 0.4 * 2.0 * radius / CFL_FLOOR_SPEED)
    scene_json = {
        "Configuration": {
            "particleRadius": radius,
            "timeStepSize": min(max_dt, 0.1 * max_dt),
            "gravitation": gravity,
            "simulationMethod": 4,
            "boundaryHandlingMethod": 0,
            "cflMethod": 1,
            "cflFactor": CFL_FACTOR,
            "cflMinTimeStepSize": min_dt,
            "cflMaxTimeStepSize": max_dt,
            "enablePartioExport": False,
            "enableVTKExport": False,
            "enableRigidBodyExport": False,
            "enableRigidBodyVTKExport": False,
            "enableStateExport": False,
            "pause": False,
        }
    }
    with open(scene_path, "w") as fh:
        json.dump(scene_json, fh, indent=1)

    # SPlisHSPlasH's C++ logger prints to stdout: keep stdout clean by sending fd 1 to stderr.
    sys.stdout.flush()
    os.dup2(2, 1)

    import pysplishsplash as sph
    import pysplishsplash.Utilities.SceneLoaderStructs as Scenes

    base = sph.Exec.SimulatorBase()
    base.init(sceneFile=scene_path, useCache=False, outputDir=os.path.join(work, "sph"),
              initialPause=False, useGui=False, stopAt=-1.0)
    scene = sph.Exec.SceneConfiguration.getCurrent().getScene()
    scene.particleRadius = radius
    for b in bodies:
        t0, q0, _, _ = b["track"].at(0.0)
        axis, ang = q_axis_angle(q0)
        scene.boundaryModels.append(Scenes.BoundaryData(
            meshFile=b["mesh"], translation=list(t0), axis=list(axis), angle=ang,
            scale=[1.0, 1.0, 1.0], isDynamic=False, isWall=False,
            samplingMode=SAMPLING_MODE, isAnimated=b["animated"]))
    scene.fluidModels.append(Scenes.FluidData(id="Fluid", samplesFile=geo_path))
    scene.materials.append(Scenes.MaterialData(id="Fluid", maxEmitterParticles=0))

    base.initSimulation()
    sim = sph.Simulation.getCurrent()
    tm = sph.TimeManager.getCurrent()

    if sim.getValueInt(sim.SIMULATION_METHOD) != 4:
        sim.setValueInt(sim.SIMULATION_METHOD, 4)
    sim.setValueInt(sim.BOUNDARY_HANDLING_METHOD, 0)
    sim.setVec3ValueReal(sim.GRAVITATION, gravity)
    sim.setValueInt(sim.CFL_METHOD, 1)
    sim.setValueFloat(sim.CFL_FACTOR, CFL_FACTOR)
    sim.setValueFloat(sim.CFL_MIN_TIMESTEPSIZE, min_dt)
    sim.setValueFloat(sim.CFL_MAX_TIMESTEPSIZE, max_dt)
    ts = sim.getTimeStep()
    ts.setValueUInt(ts.MIN_ITERATIONS, 2)
    ts.setValueUInt(ts.MAX_ITERATIONS, DFSPH_MAX_ITER)
    ts.setValueFloat(ts.MAX_ERROR, DFSPH_MAX_ERROR_PCT)
    ts.setValueUInt(ts.MAX_ITERATIONS_V, DFSPH_MAX_ITER)
    ts.setValueFloat(ts.MAX_ERROR_V, DFSPH_MAX_ERROR_V_PCT)
    ts.setValueBool(ts.USE_DIVERGENCE_SOLVER, True)

    if sim.numberOfFluidModels() != 1:
        raise Failure("expected 1 fluid model, SPlisHSPlasH made %d" % sim.numberOfFluidModels())
    fm = sim.getFluidModel(0)
    if fm.numActiveParticles() != n_fluid:
        raise Failure("SPlisHSPlasH loaded %d fluid particles, request has %d"
                      % (fm.numActiveParticles(), n_fluid))
    fm.setValueFloat(fm.DENSITY0, float(req["density_kg_m3"]))
    fm.setViscosityMethod(0)
    xsph = fm.getXSPH()
    xsph.setValueFloat(xsph.FLUID_COEFFICIENT, viscosity)
    xsph.setValueFloat(xsph.BOUNDARY_COEFFICIENT, 0.0)
    st_info = {"method": "none", "coefficient": 0.0}
    if surface_tension > 0:
        fm.setSurfaceTensionMethod(SURFACE_TENSION_METHOD)
        st = fm.getSurfaceTensionBase()
        st.setValueFloat(st.SURFACE_TENSION, surface_tension)
        st_info = {"method": SURFACE_TENSION_METHOD, "coefficient": st.getValueFloat(st.SURFACE_TENSION),
                   "boundary_coefficient": st.getValueFloat(st.SURFACE_TENSION_BOUNDARY)}
    else:
        fm.setSurfaceTensionMethod(0)
    for name in ("Partio Exporter", "VTK Exporter", "Rigid Body Exporter",
                 "Rigid Body OBJ Exporter", "Rigid Body VTK Exporter"):
        try:
            base.activateExporter(name, False)
        except Exception:
            pass

    # Output buffers in request order.
    out_pos = np.array(fluid, dtype=np.float64)
    out_vel = np.zeros_like(out_pos)
    bad = np.zeros(n_fluid, dtype=bool)

    def gather():
        """The solver's state in request order; a non-finite particle keeps its last finite
        position with zero velocity."""
        n = fm.numActiveParticles()
        ids = np.asarray(fm.getFieldBuffer("id"))[:n].astype(np.int64)
        pos = np.array(np.asarray(fm.getFieldBuffer("position"))[:n], dtype=np.float64)
        vel = np.array(np.asarray(fm.getFieldBuffer("velocity"))[:n], dtype=np.float64)
        if n != n_fluid or ids.min() < 0 or ids.max() >= n_fluid:
            raise Failure("fluid particle set changed (%d active, ids %d..%d)"
                          % (n, ids.min(), ids.max()))
        ok = np.all(np.isfinite(pos), axis=1) & np.all(np.isfinite(vel), axis=1)
        out_pos[ids[ok]] = pos[ok]
        out_vel[ids[ok]] = vel[ok]
        out_vel[ids[~ok]] = 0.0
        bad[ids[~ok]] = True
        return out_pos.copy(), out_vel.copy()

    def write_frame(k, pos, vel):
        write_ply(os.path.join(ply_tmp, "%06d.ply" % k), pos, vel, np)

    # The first step happens inside runSimulation (it performs SPlisHSPlasH's deferred
    # initialisation -- boundary sampling, boundary volumes -- and steps until stopAt).
    # A tiny stopAt makes it take exactly one step; all further steps are ours.
    base.setValueFloat(base.STOP_AT, 1.0e-9)
    t_sim0 = time.time()
    base.runSimulation()
    base.setValueFloat(base.STOP_AT, -1.0)

    if sim.numberOfBoundaryModels() != len(bodies):
        raise Failure("expected %d boundary models, SPlisHSPlasH made %d"
                      % (len(bodies), sim.numberOfBoundaryModels()))
    # SPlisHSPlasH does not keep the scene's body order (2.19 puts animated bodies last), so
    # match each boundary model to its body by its world-space mesh vertices at frame 0.
    models = []
    for i in range(sim.numberOfBoundaryModels()):
        bm = sim.getBoundaryModel(i)
        rbo = bm.getRigidBodyObject()
        models.append((bm, rbo, np.array([np.asarray(v) for v in rbo.getVertices()], dtype=np.float64).reshape(-1, 3)))
    free = list(range(len(models)))
    for b in bodies:
        t0, q0, _, _ = b["track"].at(0.0)
        want = rotate(q0, b["verts"], np) + np.array(t0)
        best, err = None, None
        for i in free:
            V = models[i][2]
            if V.shape != want.shape or models[i][1].isAnimated() != b["animated"]:
                continue
            e = float(np.abs(V - want).max())
            if err is None or e < err:
                best, err = i, e
        if best is None or err > 1e-4 + 1e-5 * float(np.abs(want).max()):
            raise Failure("cannot match body %s to a SPlisHSPlasH boundary model (error %s)"
                          % (b["name"], err))
        free.remove(best)
        b["bm"], b["rbo"] = models[best][0], models[best][1]
    n_boundary = 0
    for b in bodies:
        bm = b["bm"]
        b["boundary_particles"] = bm.numberOfParticles()
        n_boundary += b["boundary_particles"]
        if b["animated"] and not b["rbo"].isAnimated():
            raise Failure("body %s is not animated in SPlisHSPlasH" % b["name"])
    log("%d fluid particles, %d boundary particles (%s)" % (n_fluid, n_boundary, ", ".join(
        "%s %d%s" % (b["name"], b["boundary_particles"], " animated" if b["animated"] else "")
        for b in bodies)))

    def set_poses(t_sim):
        tau = t_sim - settle
        for b in bodies:
            if not b["animated"]:
                continue
            if tau < -TIME_TOL:
                t, q, v, w = b["track"].at(0.0)
                v, w = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
            else:
                t, q, v, w = b["track"].at(max(tau, 0.0))
            rbo = b["rbo"]
            rbo.setPosition(np.array(t, dtype=np.float32))
            rbo.setRotation(np.array(q, dtype=np.float32))
            rbo.setVelocity(np.array(v, dtype=np.float32))
            rbo.setAngularVelocity(np.array(w, dtype=np.float32))
        base.updateBoundaryParticles(False)

    # Particles that leave the scene (fall past the edge of the table) would fall forever and
    # shrink the CFL time step without end. Below the kill plane, 5 cm under the lowest point of
    # every body, a particle is held: its height is clamped to the plane and its velocity
    # zeroed after every step. Such particles stay in the output (N is fixed).
    lows = [fluid[:, 2].min()]
    for b in bodies:
        ks = range(b["track"].n) if b["animated"] else [0]
        for k in ks:
            t, q = b["track"].P[k, :3], tuple(b["track"].P[k, 3:])
            lows.append(float((rotate(q, b["verts"], np) + t)[:, 2].min()))
    kill_z = float(min(lows)) - 0.05
    frozen = np.zeros(n_fluid, dtype=bool)

    def hold_lost():
        n = fm.numActiveParticles()
        P = np.asarray(fm.getFieldBuffer("position"))[:n]
        m = P[:, 2] < kill_z
        if m.any():
            V = np.asarray(fm.getFieldBuffer("velocity"))[:n]
            P[m, 2] = kill_z
            V[m] = 0.0
            frozen[np.asarray(fm.getFieldBuffer("id"))[:n][m].astype(np.int64)] = True

    def check_boundary_pose():
        """The boundary particles of each animated body are where its pose says (guards the
        quaternion convention of the bindings)."""
        for b in bodies:
            if not b["animated"]:
                continue
            bm, rbo = b["bm"], b["rbo"]
            q = tuple(float(c) for c in np.asarray(rbo.getRotation()).ravel())
            t = np.asarray(rbo.getPosition(), dtype=np.float64).ravel()
            n = bm.numberOfParticles()
            for j in (0, n // 2, n - 1):
                x0 = np.asarray(bm.getPosition0(j), dtype=np.float64).reshape(1, 3)
                x = np.asarray(bm.getPosition(j), dtype=np.float64).ravel()
                if np.abs(rotate(q, x0, np) + t - x).max() > 1e-4:
                    raise Failure("boundary particles of %s are not at the body's pose" % b["name"])

    # Relaxation, before simulated time starts. An Akinci boundary particle layer acts like a
    # slab some 1.5 particle radii thick on each side of the surface, so a seeding made for an
    # exact wall (fluid particles down to ~1 radius from it) starts 40-80 % over rest density
    # along the walls. DFSPH removes the whole density error of a step in that step; with
    # errors that large its solve overshoots and the fluid blows up within a few steps. So the
    # seeding is relaxed first: steps at the frame-0 poses (the step inside runSimulation above
    # is the first) after each of which every particle's displacement is clamped to
    # RELAX_MAX_MOVE particle radii and every velocity zeroed, until the largest displacement of
    # a step is below RELAX_TOL radii (or RELAX_MAX_STEPS). Then the clock is set back to 0 and
    # the settle starts from rest. solver.json reports the steps and how far particles moved.
    x_seed_by_id = np.array(fluid, dtype=np.float64)   # the id is the index in fluid.xyz
    prev_by_id = x_seed_by_id.copy()
    sim.setValueFloat(sim.CFL_MAX_TIMESTEPSIZE, max_dt)
    sim.setValueFloat(sim.CFL_MIN_TIMESTEPSIZE, min_dt)

    def relax_clamp():
        n = fm.numActiveParticles()
        ids = np.asarray(fm.getFieldBuffer("id"))[:n].astype(np.int64)
        P = np.asarray(fm.getFieldBuffer("position"))[:n]
        V = np.asarray(fm.getFieldBuffer("velocity"))[:n]
        x = P.astype(np.float64)
        if not np.all(np.isfinite(x)):
            raise Failure("non-finite positions while relaxing the seeding")
        d = x - prev_by_id[ids]
        L = np.sqrt((d * d).sum(axis=1))
        lim = RELAX_MAX_MOVE * radius
        scale = np.minimum(1.0, lim / np.maximum(L, 1e-30))
        x = prev_by_id[ids] + d * scale[:, None]
        P[:] = x
        V[:] = 0.0
        prev_by_id[ids] = x
        return float(L.max()) if n else 0.0

    relax_moves = [relax_clamp()]
    relax_steps = 1
    while relax_steps < RELAX_MAX_STEPS and (relax_moves[-1] > RELAX_TOL * radius or relax_steps < 5):
        set_poses(-1.0e9)
        base.timeStepNoGUI()
        relax_moves.append(relax_clamp())
        relax_steps += 1
    relax_total = float(np.sqrt(((prev_by_id - x_seed_by_id) ** 2).sum(axis=1)).max())
    tm.setTime(0.0)
    relaxation = {"steps": relax_steps, "max_step_move_first_m": relax_moves[0],
                  "max_step_move_last_m": relax_moves[-1], "max_total_move_m": relax_total,
                  "mean_total_move_m": float(np.sqrt(((prev_by_id - x_seed_by_id) ** 2).sum(axis=1)).mean()),
                  "converged": relax_moves[-1] <= RELAX_TOL * radius}
    log("relaxed the seeding in %d steps (largest step move %.3g -> %.3g m; moved up to %.4g m, "
        "mean %.4g m)%s" % (relax_steps, relax_moves[0], relax_moves[-1], relax_total,
                            relaxation["mean_total_move_m"],
                            "" if relaxation["converged"] else " -- NOT converged"))

    # Stepping. The CFL condition picks each step; an output frame whose time falls inside a
    # step is interpolated linearly between the states before and after that step (forcing
    # steps to land on frame times makes tiny steps, which DFSPH takes badly).
    targets = [settle + k / fps for k in range(frames)]
    k_next = 0
    steps = 0
    dt_min, dt_max_seen = float("inf"), 0.0
    last_report = time.time()
    sim.setValueFloat(sim.CFL_MAX_TIMESTEPSIZE, max_dt)
    sim.setValueFloat(sim.CFL_MIN_TIMESTEPSIZE, min_dt)
    t_prev, x_prev, v_prev = None, None, None
    while True:
        t = tm.getTime()
        x_now, v_now = gather()
        while k_next < frames and t >= targets[k_next] - TIME_TOL:
            if t_prev is None or t - t_prev < 1e-12 or t <= targets[k_next]:
                write_frame(k_next, x_now, v_now)
            else:
                a = min(1.0, max(0.0, (targets[k_next] - t_prev) / (t - t_prev)))
                write_frame(k_next, x_prev + a * (x_now - x_prev), v_prev + a * (v_now - v_prev))
            check_boundary_pose()
            k_next += 1
            now = time.time()
            if now - last_report > 5.0 or k_next == frames or k_next == 1:
                el = now - t_sim0
                log("frame %d / %d  t=%.3f s  steps=%d  %.1f s wall, %.1f s wall per sim s"
                    % (k_next, frames, t, steps, el, el / max(t, 1e-9)))
                last_report = now
        if k_next >= frames:
            break
        t_prev, x_prev, v_prev = t, x_now, v_now
        set_poses(t)
        base.timeStepNoGUI()
        hold_lost()
        dt = tm.getTimeStepSize()
        dt_min, dt_max_seen = min(dt_min, dt), max(dt_max_seen, dt)
        steps += 1
    sim_seconds = tm.getTime()
    wall_sim = time.time() - t_sim0

    # Finish: solver log, then the final names (ply before solver.json).
    sph_log = os.path.join(work, "sph", "log", "SPH_log.txt")
    solver = {
        "engine": "SPlisHSPlasH",
        "version": pysplishsplash_version(),
        "method": "DFSPH",
        "boundary": {
            "method": "Akinci2012 boundary particles",
            "sampling": "regular triangle" if SAMPLING_MODE == 1 else "Poisson disk",
            "kinematic": "animated StaticRigidBody: pose (lerp/slerp) and velocity set before every step",
            "particles": n_boundary,
            "bodies": [{"name": b["name"], "animated": b["animated"],
                        "boundary_particles": b["boundary_particles"]} for b in bodies],
            "crop": crop,
        },
        "surface_tension": st_info,
        "viscosity": {"method": "XSPH", "coefficient": xsph.getValueFloat(xsph.FLUID_COEFFICIENT),
                      "boundary_coefficient": xsph.getValueFloat(xsph.BOUNDARY_COEFFICIENT),
                      "physical_viscosity": "none"},
        "particles": n_fluid,
        "particle_radius_m": radius,
        "initial_positions": seeding,
        "relaxation": relaxation,
        "frames": frames,
        "fps": fps,
        "settle_seconds": settle,
        "simulated_seconds": sim_seconds,
        "substeps": steps,
        "dt_min_s": dt_min if steps > 1 else None,
        "dt_max_s": dt_max_seen if steps > 1 else None,
        "dfsph": {"max_density_error_pct": DFSPH_MAX_ERROR_PCT,
                  "max_divergence_error_pct": DFSPH_MAX_ERROR_V_PCT,
                  "max_iterations": DFSPH_MAX_ITER, "cfl_factor": CFL_FACTOR,
                  "cfl_max_dt_s": max_dt, "cfl_min_dt_s": min_dt,
                  "cfl_min_dt_note": "CFL step of a %g m/s particle; faster (ejected) particles "
                                     "move more than the CFL distance per step" % CFL_FLOOR_SPEED},
        "wall_time_s": time.time() - t_wall0,
        "wall_time_simulation_s": wall_sim,
        "threads": threads_used(args),
        "non_finite_particles": int(bad.sum()),
        "kill_plane_z_m": kill_z,
        "held_below_kill_plane": int(frozen.sum()),
        "notes": ("Frame k is the state at t = settle + k/fps, interpolated linearly between "
                  "the two solver steps around that time. No particle is ever deleted; particle order is the request's. "
                  "Particles that fell below kill_plane_z_m (off the table's edge) are held there at rest "
                  "(held_below_kill_plane counts them). Particles that became non-finite (see non_finite_particles) keep their last "
                  "finite position with zero velocity. Viscosity = XSPH velocity filter "
                  "coefficient, no physical viscosity. Boundary velocity of an animated body is "
                  "constant within each output-frame interval."),
    }
    base.cleanup()
    if os.path.exists(sph_log):
        shutil.copyfile(sph_log, os.path.join(out_dir, "splishsplash.log"))
    os.rename(ply_tmp, os.path.join(out_dir, "ply"))
    shutil.rmtree(work, ignore_errors=True)
    tmp_json = os.path.join(out_dir, "tmp-solver.json")
    with open(tmp_json, "w") as fh:
        json.dump(solver, fh, indent=2)
    os.rename(tmp_json, os.path.join(out_dir, "solver.json"))
    log("done: %d frames, %d particles, %d steps, %.1f s wall (%.1f s wall per simulated s)"
        % (frames, n_fluid, steps, solver["wall_time_s"], wall_sim / max(sim_seconds, 1e-9)))


def threads_used(args):
    if args.threads is not None:
        return args.threads
    try:
        return int(os.environ.get("OMP_NUM_THREADS", "").split(",")[0])
    except ValueError:
        return os.cpu_count()


def pysplishsplash_version():
    try:
        from importlib.metadata import version
        return version("pysplishsplash")
    except Exception:
        return "unknown"


def main():
    args = parse_args(sys.argv[1:])
    try:
        prepare_process(args)
        run(args)
    except Failure as e:
        log("error: %s" % e)
        sys.exit(2)
    except KeyboardInterrupt:
        log("error: interrupted")
        sys.exit(130)
    except Exception as e:  # any unexpected failure: clear message, non-zero exit
        import traceback
        traceback.print_exc()
        log("error: %s: %s" % (type(e).__name__, e))
        sys.exit(1)


if __name__ == "__main__":
    main()
