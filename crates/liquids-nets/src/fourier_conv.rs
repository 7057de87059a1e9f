//! Large-kernel convolution through the discrete Fourier transform, built from differentiable
//! tensor operations (matrix products, permutations, concatenations), so that autodiff gives
//! its backward pass for free.
//!
//! The trunk's last layer is a 17x17 convolution, 32 -> 32 channels: computed directly (im2col
//! and one matrix product) it costs `N * 32 * 32 * 289` multiply-adds per output pixel and was
//! half of a CPU train step. In the frequency domain the convolution is a per-frequency product
//! of a `[N, C]` and a `[C, O]` complex matrix, and the transforms themselves are small dense
//! matrix products (a DFT of length `L` along one axis is a `[L_in, L]` matrix; a fast Fourier
//! transform would save little at these lengths, 50-70, and has no autodiff support). The
//! linear (not circular) result is exact: each axis is transformed at length `H + K - 1`, so no
//! output wraps around.
//!
//! For the paper's 17x17 layer at 38x50 (batch 4) this is ~0.28 G multiply-adds against 2.25 G
//! directly. It agrees with the direct convolution to float rounding (~1e-6 relative), not
//! bitwise, so inference keeps the library's convolution (the logits must equal PyTorch's) and
//! training takes this one ([`crate::model::Trunk::forward`]).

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

/// PyTorch's `conv2d(x, weight, bias, stride=1, padding=k // 2)` for an odd square kernel,
/// through the DFT.
///
/// # Shapes
/// `x`: `[N, C, H, W]`, `weight`: `[O, C, K, K]`, `bias`: `[O]` -> `[N, O, H, W]`
pub fn conv2d_same(x: Tensor<4>, weight: Tensor<4>, bias: Option<Tensor<1>>) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    let [o, _, k, _] = weight.dims();
    let device = x.device();
    let p = k / 2;
    let (lh, lw) = (h + k - 1, w + k - 1);
    let (fh, fw) = (lh, lw / 2 + 1);
    let bins = fh * fw;

    // Every transform multiplies from the left, along the leading axis, so the channels stay
    // innermost and no permutation moves single floats of the (large) kernel spectrum.
    // The input: real DFT along W, then complex DFT along H -> [2, fh, fw, N, C].
    let xs = real_dft(w, lw, |i| i, &device)
        .matmul(x.permute([3, 2, 0, 1]).reshape([w, h * n * c]))
        .reshape([2, fw, h, n * c])
        .permute([0, 2, 1, 3])
        .reshape([2 * h, fw * n * c]);
    let xs = complex_dft(h, lh, |i| i, &device)
        .matmul(xs)
        .reshape([2, fh, fw, n, c]);

    // The kernel, flipped (correlation is convolution with the flipped kernel): tap `j` at
    // position `k - 1 - j` -> [2, fh, fw, C, O].
    let ks = real_dft(k, lw, |j| k - 1 - j, &device)
        .matmul(weight.permute([3, 2, 1, 0]).reshape([k, k * c * o]))
        .reshape([2, fw, k, c * o])
        .permute([0, 2, 1, 3])
        .reshape([2 * k, fw * c * o]);
    let ks = complex_dft(k, lh, |j| k - 1 - j, &device)
        .matmul(ks)
        .reshape([2, bins, c, o]);

    // Per frequency: [N, 2C] x [[Kr, Ki], [-Ki, Kr]] ([2C, 2O]) -> [N, 2O].
    let xb = xs.permute([1, 2, 3, 0, 4]).reshape([bins, n, 2 * c]);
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
    let ys = xb.matmul(block).reshape([fh, fw, n, 2, o]);

    // Back: inverse along H, then along W, at the `same` window `p..p + H`, `p..p + W`.
    let ys = ys.permute([3, 0, 1, 2, 4]).reshape([2 * fh, fw * n * o]);
    let ys = complex_idft(lh, h, p, &device)
        .matmul(ys)
        .reshape([2, h, fw, n * o])
        .permute([0, 2, 1, 3])
        .reshape([2 * fw, h * n * o]);
    let y = real_idft(lw, w, p, &device)
        .matmul(ys)
        .reshape([w, h, n, o])
        .permute([2, 3, 1, 0]);
    match bias {
        Some(b) => y + b.reshape([1, o, 1, 1]),
        None => y,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::module::conv2d;
    use burn::tensor::ops::ConvOptions;
    use burn::tensor::Distribution;

    fn max_abs(a: Tensor<4>, b: Tensor<4>) -> (f32, f32) {
        let (a, b) = (
            a.into_data().try_into_vec::<f32>().unwrap(),
            b.into_data().try_into_vec::<f32>().unwrap(),
        );
        let scale = b.iter().fold(0f32, |m, v| m.max(v.abs()));
        let err = a
            .iter()
            .zip(&b)
            .fold(0f32, |m, (x, y)| m.max((x - y).abs()));
        (err, scale)
    }

    #[test]
    fn the_fourier_convolution_equals_the_direct_one_in_values_and_gradients() {
        let dev = Device::flex().autodiff();
        for (n, c, o, k, h, w) in [(2, 3, 4, 17, 12, 9), (1, 5, 2, 5, 7, 8), (2, 4, 3, 9, 1, 6)] {
            let x0 = Tensor::<4>::random([n, c, h, w], Distribution::Normal(0.0, 1.0), &dev);
            let w0 = Tensor::<4>::random([o, c, k, k], Distribution::Normal(0.0, 0.1), &dev);
            let b0 = Tensor::<1>::random([o], Distribution::Normal(0.0, 1.0), &dev);
            let (xa, wa, ba) = (
                x0.clone().require_grad(),
                w0.clone().require_grad(),
                b0.clone().require_grad(),
            );
            let (xb, wb, bb) = (x0.require_grad(), w0.require_grad(), b0.require_grad());
            let ya = conv2d_same(xa.clone(), wa.clone(), Some(ba.clone()));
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
