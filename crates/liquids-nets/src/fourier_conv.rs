//! Large-kernel convolution through the discrete Fourier transform, built from differentiable
//! tensor operations (matrix products, permutations, concatenations), so that autodiff gives
//! its backward pass for free.
//!
//! The trunk's last layer is a 17x17 convolution, 32 -> 32 channels: computed directly (im2col
//! and one matrix product) it costs `32 * 289` multiply-adds per output value and was half of a
//! CPU train step. In the frequency domain a convolution is, per frequency, the product of an
//! `[N, C]` and a `[C, O]` complex matrix, and each transform is a small dense matrix product
//! (a DFT of length `L` along one axis is an `[L, L_in]` matrix; a fast Fourier transform would
//! save little at these lengths, 20-40, and has no autodiff support). The image is cut into
//! tiles of ~20x20 (overlap-add): each tile is transformed at lengths `tile + k - 1`, so the
//! result is the exact linear (not circular) convolution, the transforms cost `O(tile)` per
//! pixel, and every frequency's product has `tiles * N` rows.
//!
//! For the paper's 17x17 layer at 38x50, batch 4, forward and backward take 35-45 ms against
//! the library's 215-280 ms (`cargo run --release -p liquids-nets --example train_profile`).
//! The result agrees with the direct convolution to float rounding (~1e-6 relative), not
//! bitwise. For 5x5 kernels it is no faster than the library, which keeps them.

use std::f64::consts::PI;

use burn::tensor::{Device, Tensor, TensorData};

/// The linear map from `inputs` to `outputs` entries whose coefficient from input `i` to
/// output `o` is `f(i, o)`, as the constant `[outputs, inputs]` matrix that multiplies from the
/// left.
fn matrix(
    inputs: usize,
    outputs: usize,
    device: &Device,
    f: impl Fn(usize, usize) -> f64,
) -> Tensor<2> {
    let mut v = Vec::with_capacity(inputs * outputs);
    for o in 0..outputs {
        for i in 0..inputs {
            v.push(f(i, o) as f32);
        }
    }
    Tensor::from_data(TensorData::new(v, [outputs, inputs]), device)
}

/// Real input of length `n` (sample `i` sits at position `pos(i)`) to the `l / 2 + 1` bins of
/// its DFT of length `l`: `[2 * bins, n]`, real parts then imaginary parts.
fn real_dft(n: usize, l: usize, pos: impl Fn(usize) -> usize, device: &Device) -> Tensor<2> {
    let bins = l / 2 + 1;
    matrix(n, 2 * bins, device, |i, c| {
        let f = c % bins;
        let a = -2.0 * PI * (f * pos(i) % l) as f64 / l as f64;
        if c < bins {
            a.cos()
        } else {
            a.sin()
        }
    })
}

/// Complex input of length `n` (real parts then imaginary parts, sample `i` at `pos(i)`) to
/// its full DFT of length `l`: `[2l, 2n]`, the block matrix `[[C, -S], [S, C]]` of
/// `e^{-2 pi i f pos / l} = C + i S`.
fn complex_dft(n: usize, l: usize, pos: impl Fn(usize) -> usize, device: &Device) -> Tensor<2> {
    matrix(2 * n, 2 * l, device, |r, c| {
        let (i, im_in) = (r % n, r >= n);
        let (f, im_out) = (c % l, c >= l);
        let a = -2.0 * PI * (f * pos(i) % l) as f64 / l as f64;
        match (im_in, im_out) {
            (false, false) | (true, true) => a.cos(),
            (false, true) => a.sin(),
            (true, false) => -a.sin(),
        }
    })
}

/// The inverse of [`complex_dft`] at the `m` positions `off..off + m` only: `[2m, 2l]`.
fn complex_idft(l: usize, m: usize, off: usize, device: &Device) -> Tensor<2> {
    matrix(2 * l, 2 * m, device, |r, c| {
        let (f, im_in) = (r % l, r >= l);
        let (t, im_out) = (c % m, c >= m);
        let a = 2.0 * PI * (f * (t + off) % l) as f64 / l as f64;
        let (cos, sin) = (a.cos() / l as f64, a.sin() / l as f64);
        match (im_in, im_out) {
            (false, false) | (true, true) => cos,
            (false, true) => sin,
            (true, false) => -sin,
        }
    })
}

/// The inverse of [`real_dft`] (a Hermitian spectrum's `l / 2 + 1` bins, real parts then
/// imaginary parts) at the real positions `off..off + m`: `[m, 2 * bins]`.
fn real_idft(l: usize, m: usize, off: usize, device: &Device) -> Tensor<2> {
    let bins = l / 2 + 1;
    matrix(2 * bins, m, device, |r, t| {
        let f = r % bins;
        // Bins 1 .. l/2 (exclusive of the Nyquist bin of an even length) stand for two.
        let weight = if f == 0 || 2 * f == l { 1.0 } else { 2.0 } / l as f64;
        let a = 2.0 * PI * (f * (t + off) % l) as f64 / l as f64;
        if r < bins {
            weight * a.cos()
        } else {
            -weight * a.sin()
        }
    })
}

/// Tile sizes `[rows, columns]` for a `k x k` kernel on `h x w` maps: each axis cut into the
/// fewest tiles of at most `target` (at least `k - 1`, so that a tile's overlap reaches only
/// its next neighbour), as equal as possible.
pub fn tiles(h: usize, w: usize, k: usize, target: usize) -> [usize; 2] {
    let side = |n: usize| {
        let t = target.max(k - 1).max(1);
        n.div_ceil(n.div_ceil(t)).max(k - 1).max(1)
    };
    [side(h), side(w)]
}

/// The tile edge [`conv2d_same`] aims at for a `k x k` kernel: measured fastest on the
/// trunk's layers (`cargo run --release -p liquids-nets --example train_profile`).
fn target_tile(k: usize) -> usize {
    if k >= 9 {
        20
    } else {
        16
    }
}

/// PyTorch's `conv2d(x, weight, bias, stride=1, padding=k // 2)` for an odd square kernel,
/// through the DFT, on tiles chosen by [`tiles`].
///
/// # Shapes
/// `x`: `[N, C, H, W]`, `weight`: `[O, C, K, K]`, `bias`: `[O]` -> `[N, O, H, W]`
pub fn conv2d_same(x: Tensor<4>, weight: Tensor<4>, bias: Option<Tensor<1>>) -> Tensor<4> {
    let [_, _, h, w] = x.dims();
    let k = weight.dims()[2];
    conv2d_same_tiled(x, weight, bias, tiles(h, w, k, target_tile(k)))
}

/// [`conv2d_same`] on tiles of `[a, b]` pixels (overlap-add): each tile is transformed at
/// lengths `a + k - 1` and `b + k - 1`, so the transforms cost `O(a + b)` per pixel and every
/// frequency's channel product is a `[tiles * N, 2C] x [2C, 2O]` matrix product. `a` and `b`
/// must be at least `k - 1`.
///
/// # Shapes
/// `x`: `[N, C, H, W]`, `weight`: `[O, C, K, K]`, `bias`: `[O]` -> `[N, O, H, W]`
pub fn conv2d_same_tiled(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    [a, b]: [usize; 2],
) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    let [o, _, k, _] = weight.dims();
    assert!(
        a + 1 >= k && b + 1 >= k,
        "tiles {a}x{b} under the kernel's {k} - 1"
    );
    let device = x.device();
    let p = k / 2;
    let (th, tw) = (h.div_ceil(a), w.div_ceil(b));
    let (lh, lw) = (a + k - 1, b + k - 1);
    let (fh, fw) = (lh, lw / 2 + 1);
    let bins = fh * fw;
    let m = th * tw * n;

    // Zero-pad to whole tiles; every transform multiplies from the left, along the leading
    // axis, so the channels stay innermost.
    let x = pad_to(x, 2, th * a);
    let x = pad_to(x, 3, tw * b);
    // [b, a, TH, TW, N, C]: real DFT along the tile's columns, then complex along its rows
    // -> [2, fh, fw, TH * TW * N, C].
    let xs = x
        .reshape([n, c, th, a, tw, b])
        .permute([5, 3, 2, 4, 0, 1])
        .reshape([b, a * m * c]);
    let xs = real_dft(b, lw, |i| i, &device)
        .matmul(xs)
        .reshape([2, fw, a, m * c])
        .permute([0, 2, 1, 3])
        .reshape([2 * a, fw * m * c]);
    let xs = complex_dft(a, lh, |i| i, &device)
        .matmul(xs)
        .reshape([2, fh, fw, m, c]);

    // The kernel, flipped (correlation is convolution with the flipped kernel): tap `j` at
    // position `k - 1 - j` -> [2, fh * fw, C, O].
    let ks = real_dft(k, lw, |j| k - 1 - j, &device)
        .matmul(weight.permute([3, 2, 1, 0]).reshape([k, k * c * o]))
        .reshape([2, fw, k, c * o])
        .permute([0, 2, 1, 3])
        .reshape([2 * k, fw * c * o]);
    let ks = complex_dft(k, lh, |j| k - 1 - j, &device)
        .matmul(ks)
        .reshape([2, bins, c, o]);

    // Per frequency: [tiles * N, 2C] x [[Kr, Ki], [-Ki, Kr]] ([2C, 2O]) -> [tiles * N, 2O].
    let xb = xs.permute([1, 2, 3, 0, 4]).reshape([bins, m, 2 * c]);
    let kr = ks
        .clone()
        .slice([0..1, 0..bins, 0..c, 0..o])
        .reshape([bins, c, o]);
    let ki = ks.slice([1..2, 0..bins, 0..c, 0..o]).reshape([bins, c, o]);
    let block = Tensor::cat(
        vec![
            Tensor::cat(vec![kr.clone(), ki.clone()], 2),
            Tensor::cat(vec![ki.neg(), kr], 2),
        ],
        1,
    );
    let ys = xb
        .matmul(block)
        .reshape([fh, fw, m, 2, o])
        .permute([3, 0, 1, 2, 4])
        .reshape([2 * fh, fw * m * o]);

    // Back along the rows, all `lh` positions of each tile's (linear) result, added to the
    // next tile's where they overlap: [2, a, fw, TH + 1, TW * N * O].
    let ys = complex_idft(lh, lh, 0, &device)
        .matmul(ys)
        .reshape([2, lh, fw, th, tw * n * o]);
    let ys = overlap_add(ys, 1, 3, a);
    // Back along the columns, the same: [b, a, TH + 1, TW + 1, N, O].
    let ys = ys
        .permute([0, 2, 1, 3, 4])
        .reshape([2 * fw, a * (th + 1) * tw * n * o]);
    let ys = real_idft(lw, lw, 0, &device)
        .matmul(ys)
        .reshape([lw, a, th + 1, tw, n * o]);
    let ys = overlap_add(ys, 0, 3, b).reshape([b, a, th + 1, tw + 1, n, o]);

    // The full linear result, of which `same` is the window `p..p + H`, `p..p + W`.
    let y = ys
        .permute([4, 5, 2, 1, 3, 0])
        .reshape([n, o, (th + 1) * a, (tw + 1) * b])
        .slice([0..n, 0..o, p..p + h, p..p + w]);
    match bias {
        Some(bias) => y + bias.reshape([1, o, 1, 1]),
        None => y,
    }
}

/// `x` zero-padded at the end of axis `axis` to length `len`.
fn pad_to<const D: usize>(x: Tensor<D>, axis: usize, len: usize) -> Tensor<D> {
    let mut dims = x.dims();
    if dims[axis] >= len {
        return x;
    }
    dims[axis] = len - dims[axis];
    let zeros = Tensor::zeros(dims, &x.device());
    Tensor::cat(vec![x, zeros], axis)
}

/// Overlap-add of tiles: `x` holds along `axis` each tile's result of length `len >= t`
/// (tile `j` starting at `j * t` of the whole) and along `tiles` the tiles; returns length `t`
/// along `axis` and one more tile, the entries beyond `t` added to the next tile's first.
fn overlap_add<const D: usize>(x: Tensor<D>, axis: usize, tiles: usize, t: usize) -> Tensor<D> {
    let dims = x.dims();
    let len = dims[axis];
    let device = x.device();
    let mut ranges = dims.map(|d| 0..d);
    ranges[axis] = 0..t;
    let head = x.clone().slice(ranges.clone());
    ranges[axis] = t..len;
    let tail = pad_to(x.slice(ranges), axis, t);
    let mut one = head.dims();
    one[tiles] = 1;
    let zero = Tensor::<D>::zeros(one, &device);
    Tensor::cat(vec![head, zero.clone()], tiles) + Tensor::cat(vec![zero, tail], tiles)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::max_abs_diff as max_abs;
    use burn::tensor::module::conv2d;
    use burn::tensor::ops::ConvOptions;
    use burn::tensor::Distribution;

    #[test]
    fn the_fourier_convolution_equals_the_direct_one_in_values_and_gradients() {
        let dev = Device::flex().autodiff();
        for (n, c, o, k, h, w, tile) in [
            (2, 3, 4, 17, 12, 9, [16, 16]),
            (1, 5, 2, 5, 7, 8, [7, 8]),
            (2, 4, 3, 9, 1, 6, [8, 8]),
            (2, 3, 4, 5, 13, 19, [4, 6]),
            (1, 2, 3, 17, 40, 37, [16, 20]),
            (2, 3, 2, 5, 9, 10, tiles(9, 10, 5, 4)),
        ] {
            let x0 = Tensor::<4>::random([n, c, h, w], Distribution::Normal(0.0, 1.0), &dev);
            let w0 = Tensor::<4>::random([o, c, k, k], Distribution::Normal(0.0, 0.1), &dev);
            let b0 = Tensor::<1>::random([o], Distribution::Normal(0.0, 1.0), &dev);
            let (xa, wa, ba) = (
                x0.clone().require_grad(),
                w0.clone().require_grad(),
                b0.clone().require_grad(),
            );
            let (xb, wb, bb) = (x0.require_grad(), w0.require_grad(), b0.require_grad());
            let ya = conv2d_same_tiled(xa.clone(), wa.clone(), Some(ba.clone()), tile);
            let yb = conv2d(
                xb.clone(),
                wb.clone(),
                Some(bb.clone()),
                ConvOptions::new([1, 1], [k / 2, k / 2], [1, 1], 1),
            );
            let (err, scale) = max_abs(ya.clone(), yb.clone());
            assert!(
                err <= 1e-5 * scale.max(1.0),
                "values {k}x{k} at {h}x{w}: {err}"
            );
            let g = Tensor::<4>::random(ya.dims(), Distribution::Normal(0.0, 1.0), &dev);
            let (ga, gb) = ((ya * g.clone()).sum().backward(), (yb * g).sum().backward());
            let (e, s) = max_abs(xa.grad(&ga).unwrap(), xb.grad(&gb).unwrap());
            assert!(e <= 1e-5 * s.max(1.0), "input gradient {k}x{k}: {e} of {s}");
            let (e, s) = max_abs(wa.grad(&ga).unwrap(), wb.grad(&gb).unwrap());
            assert!(
                e <= 1e-5 * s.max(1.0),
                "weight gradient {k}x{k}: {e} of {s}"
            );
            let (ea, eb) = (ba.grad(&ga).unwrap(), bb.grad(&gb).unwrap());
            let (e, s) = max_abs(ea.reshape([1, 1, 1, o]), eb.reshape([1, 1, 1, o]));
            assert!(e <= 1e-5 * s.max(1.0), "bias gradient {k}x{k}: {e} of {s}");
        }
    }
}
