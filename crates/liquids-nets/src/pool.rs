//! Max-pooling followed by ReLU, `relu(max_pool2d(x, k, s, k // 2))` as in PyTorch, on the
//! CPU: windowed maxima per axis (van Herk / Gil-Werman for long windows) for inference, and
//! for training the positions of the maxima with a hand-written backward pass (a burn backend
//! extension) that sends each output's gradient to its maximum.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Backend, Dispatch, Flex};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use burn_flex::FlexTensor;
use rayon::prelude::*;
use std::sync::Arc;

/// Max-pool with kernel `k`, stride `s`, padding `k / 2` (padded with -inf), then ReLU,
/// exactly as PyTorch's `relu(max_pool2d(x, k, s, k // 2))`.
///
/// On the CPU (`flex`) device this is our [`PoolRelu`] primitive: without a gradient the
/// windowed maxima alone ([`pool_relu_values`]; burn flex's pool took 70-85 ms per call at the
/// paper's sizes, ours a few); when training, the positions of the maxima ([`pool_argmax`],
/// first in row-major order on ties, as PyTorch) kept for the backward pass, which adds each
/// output's gradient at its maximum (where the ReLU passed it). Other devices take the
/// library's pool.
pub fn pool_relu(x: Tensor<4>, k: usize, s: usize) -> Tensor<4> {
    if x.device().without_autodiff() == Device::flex() {
        return Tensor::from_dispatch(<Dispatch as PoolRelu>::pool_relu(x.into_dispatch(), k, s));
    }
    library_pool_relu(x, k, s)
}

/// [`pool_relu`] as a primitive of the CPU backend and of its autodiff wrapper.
#[backend_extension(Flex, Autodiff)]
pub trait PoolRelu: Backend {
    /// `relu(max_pool2d(x, k, s, k // 2))`: `[N, C, H, W]` -> `[N, C, H', W']`.
    fn pool_relu(x: FloatTensor<Self>, k: usize, s: usize) -> FloatTensor<Self>;
}

/// The values of a flex tensor as contiguous `f32` and its dimensions.
fn flex_values(t: &FlexTensor) -> (FlexTensor, [usize; 4]) {
    let (t, d) = crate::cpu::contiguous_f32(t);
    (t, [d[0], d[1], d[2], d[3]])
}

fn out_dims([n, c, h, w]: [usize; 4], k: usize, s: usize) -> [usize; 4] {
    let p = k / 2;
    [n, c, (h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1]
}

impl PoolRelu for Flex {
    fn pool_relu(x: FlexTensor, k: usize, s: usize) -> FlexTensor {
        let (x, dims) = flex_values(&x);
        let out = pool_relu_values(x.as_slice::<f32>().unwrap_or(&[]), dims, k, s);
        crate::cpu::flex_tensor(out, out_dims(dims, k, s).to_vec())
    }
}

/// Where each output's gradient goes: the flat input position of its window's maximum, or
/// `u32::MAX` where the ReLU cut it (maximum <= 0).
#[derive(Clone, Debug)]
struct PoolState {
    to: Arc<[u32]>,
    input: [usize; 4],
}

#[derive(Debug)]
struct PoolReluBackward;

impl Backward<Flex, 1> for PoolReluBackward {
    type State = PoolState;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node] = ops.parents;
        let g = grads.consume::<Flex>(&ops.node);
        let Some(node) = node else { return };
        let (g, [n, c, oh, ow]) = flex_values(&g);
        let g = g.as_slice::<f32>().unwrap_or(&[]);
        let [_, _, h, w] = ops.state.input;
        let mut dx = vec![0f32; n * c * h * w];
        dx.par_chunks_mut(h * w)
            .zip(g.par_chunks(oh * ow))
            .zip(ops.state.to.par_chunks(oh * ow))
            .for_each(|((d, g), to)| {
                for (&t, &v) in to.iter().zip(g) {
                    if t != u32::MAX {
                        d[t as usize] += v;
                    }
                }
            });
        let dx = crate::cpu::flex_tensor(dx, ops.state.input.to_vec());
        grads.register::<Flex>(node.id, dx);
    }
}

impl<C: CheckpointStrategy> PoolRelu for Autodiff<Flex, C> {
    fn pool_relu(x: FloatTensor<Self>, k: usize, s: usize) -> FloatTensor<Self> {
        match PoolReluBackward
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (v, input) = flex_values(x.primitive());
                let v = v.as_slice::<f32>().unwrap_or(&[]);
                let [n, c, h, w] = input;
                let (oh, ow, mut to) = pool_argmax(v, input, k, s);
                let mut out = vec![0f32; n * c * oh * ow];
                // The maxima's values; where the ReLU cuts one, its gradient goes nowhere.
                out.par_chunks_mut(oh * ow)
                    .zip(to.par_chunks_mut(oh * ow))
                    .zip(v.par_chunks(h * w))
                    .for_each(|((o, t), plane)| {
                        for (o, t) in o.iter_mut().zip(t.iter_mut()) {
                            let m = plane[*t as usize];
                            if m > 0.0 {
                                *o = m;
                            } else {
                                *t = u32::MAX;
                            }
                        }
                    });
                let out = crate::cpu::flex_tensor(out, vec![n, c, oh, ow]);
                let state = PoolState {
                    to: to.into(),
                    input,
                };
                prep.finish(state, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::pool_relu(x.into_primitive(), k, s)),
        }
    }
}

/// Windowed (value, position) maxima over `k` padded by `k / 2`, every `s`-th window, of the
/// `n` entries `val(0..n)`: first position on ties. Naive for `k <= 8`, else van Herk /
/// Gil-Werman with positions.
fn window_argmax(
    n: usize,
    k: usize,
    s: usize,
    val: impl Fn(usize) -> f32,
    out: &mut [(f32, u32)],
    scratch: &mut Vec<(f32, u32)>,
) {
    let p = k / 2;
    let count = (n + 2 * p - k) / s + 1;
    let at = |i: isize| {
        if i < 0 || i as usize >= n {
            (f32::NEG_INFINITY, u32::MAX)
        } else {
            (val(i as usize), i as u32)
        }
    };
    if k <= 8 {
        for (o, dst) in out.iter_mut().enumerate().take(count) {
            let a = (o * s) as isize - p as isize;
            let mut m = (f32::NEG_INFINITY, u32::MAX);
            for j in 0..k as isize {
                let e = at(a + j);
                if e.0 > m.0 || m.1 == u32::MAX && e.1 != u32::MAX {
                    m = e;
                }
            }
            *dst = m;
        }
        return;
    }
    let len = n + 2 * p;
    let blocks = len.div_ceil(k) * k;
    scratch.clear();
    scratch.resize(2 * blocks, (f32::NEG_INFINITY, u32::MAX));
    let (g, h) = scratch.split_at_mut(blocks);
    // Later entries replace only when strictly larger (g) / earlier ones win ties (h).
    for i in 0..blocks {
        let e = at(i as isize - p as isize);
        g[i] = if i % k == 0 || e.0 > g[i - 1].0 || g[i - 1].1 == u32::MAX && e.1 != u32::MAX {
            e
        } else {
            g[i - 1]
        };
    }
    for i in (0..blocks).rev() {
        let e = at(i as isize - p as isize);
        h[i] = if i % k == k - 1 || e.0 >= h[i + 1].0 && e.1 != u32::MAX || h[i + 1].1 == u32::MAX {
            e
        } else {
            h[i + 1]
        };
    }
    for (o, dst) in out.iter_mut().enumerate().take(count) {
        let a = o * s;
        let (l, r) = (h[a], g[a + k - 1]);
        *dst = if l.1 != u32::MAX && (l.0 >= r.0 || r.1 == u32::MAX) {
            l
        } else {
            r
        };
    }
}

/// Per plane of the `[n, c, h, w]` values `v`, the flat position (`y * w + x`) of the maximum
/// of every pooling window: `(out height, out width, positions)` (plane-major).
fn pool_argmax(
    v: &[f32],
    [n, c, h, w]: [usize; 4],
    k: usize,
    s: usize,
) -> (usize, usize, Vec<u32>) {
    let p = k / 2;
    let (oh, ow) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
    let mut idx = vec![0u32; n * c * oh * ow];
    if k <= 8 {
        idx.par_chunks_mut(oh * ow)
            .zip(v.par_chunks(h * w))
            .for_each_init(
                || {
                    (
                        (vec![0f32; w], vec![0u32; w]),
                        (
                            vec![f32::NEG_INFINITY; w + 2 * p],
                            vec![u32::MAX; w + 2 * p],
                        ),
                    )
                },
                |((colv, coly), (pv, py)), (dst, plane)| {
                    small_window_argmax(plane, [h, w], k, s, (colv, coly), (pv, py), dst)
                },
            );
        return (oh, ow, idx);
    }
    idx.par_chunks_mut(oh * ow)
        .zip(v.par_chunks(h * w))
        .for_each_init(
            || {
                (
                    vec![(0f32, 0u32); h * ow],
                    vec![(0f32, 0u32); oh],
                    Vec::new(),
                )
            },
            |(rows, col, scratch), (dst, plane)| {
                for y in 0..h {
                    let row = &plane[y * w..(y + 1) * w];
                    window_argmax(
                        w,
                        k,
                        s,
                        |i| row[i],
                        &mut rows[y * ow..(y + 1) * ow],
                        scratch,
                    );
                }
                for x in 0..ow {
                    window_argmax(h, k, s, |i| rows[i * ow + x].0, col, scratch);
                    for (y, e) in col.iter().enumerate() {
                        let r = e.1 as usize;
                        dst[y * ow + x] = (r * w + rows[r * ow + x].1 as usize) as u32;
                    }
                }
            },
        );
    (oh, ow, idx)
}

/// [`pool_argmax`] of one `[h, w]` plane for windows of `k <= 8`: per output row, the
/// maximum of each column over the window's rows (a pass over whole rows, branch-free so that
/// the compiler vectorises it), then of those over each window's columns. First position in
/// row-major order on ties, as the library and PyTorch: the earlier row wins, then the earlier
/// column. `colv`, `coly` hold `w` entries; `pv`, `py` `w + 2 * (k / 2)` with -inf and
/// `u32::MAX` in the `k / 2` entries at each end.
#[allow(clippy::too_many_arguments)]
fn small_window_argmax(
    plane: &[f32],
    [h, w]: [usize; 2],
    k: usize,
    s: usize,
    (colv, coly): (&mut [f32], &mut [u32]),
    (pv, py): (&mut [f32], &mut [u32]),
    dst: &mut [u32],
) {
    let p = k / 2;
    let ow = (w + 2 * p - k) / s + 1;
    for (oy, out) in dst.chunks_mut(ow).enumerate() {
        let y0 = (oy * s).saturating_sub(p);
        let y1 = (oy * s + k - p).min(h);
        colv.copy_from_slice(&plane[y0 * w..(y0 + 1) * w]);
        coly.fill(y0 as u32);
        for y in y0 + 1..y1 {
            let row = &plane[y * w..(y + 1) * w];
            let yy = y as u32;
            let (colv, coly) = (&mut colv[..w], &mut coly[..w]);
            for x in 0..w {
                let (v, old) = (row[x], colv[x]);
                let m = ((v > old) as u32).wrapping_neg();
                colv[x] = old.max(v);
                coly[x] = (yy & m) | (coly[x] & !m);
            }
        }
        pv[p..p + w].copy_from_slice(colv);
        py[p..p + w].copy_from_slice(coly);
        for (ox, o) in out.iter_mut().enumerate() {
            let a = ox * s;
            let (mut bv, mut by, mut bx) = (pv[a], py[a], a as u32);
            for x in a + 1..a + k {
                let (v, y) = (pv[x], py[x]);
                let m = (((v > bv) | ((v == bv) & (y < by))) as u32).wrapping_neg();
                bv = if m != 0 { v } else { bv };
                by = (y & m) | (by & !m);
                bx = (x as u32 & m) | (bx & !m);
            }
            *o = (by as usize * w + bx as usize - p) as u32;
        }
    }
}

fn library_pool_relu(x: Tensor<4>, k: usize, s: usize) -> Tensor<4> {
    relu(burn::tensor::module::max_pool2d(
        x,
        burn::tensor::ops::MaxPoolOptions::new([k, k])
            .with_stride([s, s])
            .with_padding([k / 2, k / 2]),
    ))
}

/// Windowed maxima of `src` (length `n`, stride `step` between entries) over windows of `k`
/// padded by `k / 2` with -inf, every `s`-th window, into `dst` (stride `dst_step`). Windows
/// of more than 8 use van Herk / Gil-Werman's prefix and suffix maxima (3 comparisons per
/// entry whatever `k`).
#[allow(clippy::too_many_arguments)]
fn window_max(
    src: &[f32],
    n: usize,
    step: usize,
    k: usize,
    s: usize,
    dst: &mut [f32],
    dst_step: usize,
    scratch: &mut Vec<f32>,
) {
    let p = k / 2;
    let count = (n + 2 * p - k) / s + 1;
    let at = |i: isize| {
        if i < 0 || i as usize >= n {
            f32::NEG_INFINITY
        } else {
            src[i as usize * step]
        }
    };
    if k <= 8 {
        for o in 0..count {
            let a = (o * s) as isize - p as isize;
            let mut m = f32::NEG_INFINITY;
            for j in 0..k as isize {
                m = m.max(at(a + j));
            }
            dst[o * dst_step] = m;
        }
        return;
    }
    // Padded sequence of length len = n + 2p, in blocks of k: g = prefix maxima within each
    // block, h = suffix maxima; the window [a, a + k) is max(h[a], g[a + k - 1]).
    let len = n + 2 * p;
    let blocks = len.div_ceil(k) * k;
    scratch.clear();
    scratch.resize(2 * blocks, f32::NEG_INFINITY);
    let (g, h) = scratch.split_at_mut(blocks);
    for i in 0..blocks {
        let v = at(i as isize - p as isize);
        g[i] = if i % k == 0 { v } else { g[i - 1].max(v) };
    }
    for i in (0..blocks).rev() {
        let v = at(i as isize - p as isize);
        h[i] = if i % k == k - 1 || i + 1 == blocks {
            v
        } else {
            h[i + 1].max(v)
        };
    }
    for o in 0..count {
        let a = o * s;
        dst[o * dst_step] = h[a].max(g[a + k - 1]);
    }
}

/// [`pool_relu`] as a direct CPU kernel on the tensor's values (no gradient): per plane, the
/// windowed maxima along the width, then along the height, then the ReLU.
fn pool_relu_values(v: &[f32], [n, c, h, w]: [usize; 4], k: usize, s: usize) -> Vec<f32> {
    let [_, _, oh, ow] = out_dims([n, c, h, w], k, s);
    let mut out = vec![0f32; n * c * oh * ow];
    out.par_chunks_mut(oh * ow)
        .zip(v.par_chunks(h * w))
        .for_each_init(
            || (vec![0f32; h * ow], Vec::new()),
            |(rows, scratch), (dst, plane)| {
                for y in 0..h {
                    window_max(&plane[y * w..], w, 1, k, s, &mut rows[y * ow..], 1, scratch);
                }
                for x in 0..ow {
                    window_max(&rows[x..], h, ow, k, s, &mut dst[x..], ow, scratch);
                }
                for d in dst.iter_mut() {
                    *d = d.max(0.0);
                }
            },
        );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn the_training_pool_gives_the_library_pools_values_and_gradients() {
        let dev = Device::flex().autodiff();
        for (k, s, h, w) in [
            (5, 2, 21, 30),
            (5, 1, 9, 11),
            (17, 1, 12, 9),
            (17, 1, 30, 40),
            (9, 2, 19, 23),
            (5, 2, 1, 1),
            (5, 2, 20, 30),
            (5, 1, 9, 13),
            (17, 1, 12, 10),
        ] {
            // Every other case on few levels, so that windows hold ties (as flat image regions
            // do): both pools then pick the first maximum in row-major order.
            let x0 = Tensor::<4>::random([2, 3, h, w], Distribution::Normal(0.0, 1.0), &dev);
            let x0 = if (h + w) % 2 == 0 { x0.round() } else { x0 };
            let (xa, xb) = (x0.clone().require_grad(), x0.require_grad());
            let ya = pool_relu(xa.clone() * 1.0, k, s);
            let yb = library_pool_relu(xb.clone() * 1.0, k, s);
            let (va, vb) = (
                ya.to_data().try_to_vec::<f32>().unwrap(),
                yb.to_data().try_to_vec::<f32>().unwrap(),
            );
            assert_eq!(va, vb, "values k {k} s {s} {h}x{w}");
            let weights = Tensor::<4>::random(ya.dims(), Distribution::Default, &dev);
            let (ga, gb) = (
                (ya * weights.clone()).sum().backward(),
                (yb * weights).sum().backward(),
            );
            let (da, db) = (
                xa.grad(&ga).unwrap().to_data().try_to_vec::<f32>().unwrap(),
                xb.grad(&gb).unwrap().to_data().try_to_vec::<f32>().unwrap(),
            );
            assert_eq!(da, db, "gradients k {k} s {s} {h}x{w}");
        }
    }

    #[test]
    fn the_pool_passes_gradients_when_training() {
        let dev = Device::flex().autodiff();
        let w =
            Tensor::<4>::random([1, 2, 9, 11], Distribution::Normal(0.0, 1.0), &dev).require_grad();
        let y = pool_relu(w.clone() * 2.0, 5, 2);
        assert!(y.is_tracked());
        let g = y.sum().backward();
        let gw = w.grad(&g).expect("a gradient reaches the pool's input");
        let v = gw.to_data().try_to_vec::<f32>().unwrap();
        // One 2 per maximum that is positive, 0 elsewhere.
        assert!(v.contains(&2.0) && v.iter().all(|&x| x == 0.0 || x >= 2.0));
    }

    #[test]
    fn the_direct_pool_equals_the_library_pool() {
        let dev = Device::flex();
        for (k, s, h, w) in [
            (5, 2, 21, 30),
            (5, 1, 9, 11),
            (17, 1, 12, 9),
            (17, 1, 30, 40),
            (5, 2, 4, 5),
            (17, 1, 5, 3),
            (9, 2, 19, 23),
            (5, 2, 1, 1),
        ] {
            let x = Tensor::<4>::random([2, 3, h, w], Distribution::Normal(0.0, 1.0), &dev);
            let want = library_pool_relu(x.clone(), k, s);
            let got = pool_relu(x, k, s);
            assert_eq!(got.dims(), want.dims(), "k {k} s {s} {h}x{w}");
            let (a, b) = (
                got.to_data().try_to_vec::<f32>().unwrap(),
                want.to_data().try_to_vec::<f32>().unwrap(),
            );
            assert_eq!(a, b, "k {k} s {s} {h}x{w}");
        }
    }
}
