//! The trunk's and the feedback's 5x5 convolutions on the CPU: im2col and one matrix product
//! per chunk of output rows, forward and backward, as a burn backend extension with its own
//! backward pass.
//!
//! burn flex computes the same algorithm, but its im2col walks the tensor element by element;
//! ours copies whole shifted rows (memcpy speed) into chunks of at most 32 MB and calls the
//! AVX-512 `gemm` kernels directly. Measured (`cargo run --release -p liquids-nets --example
//! layers`, library -> ours): the first layer (3 -> 32 at 300x400) at inference 21 -> 11 ms;
//! forward + backward at batch 4, 3 -> 32 at 152x200 44 -> 38 ms, 32 -> 32 at 76x100 80 -> 60
//! ms; the LSTM-CNN's first feedback (2 -> 20 at 152x200) 8.2 -> 4.2 ms. Results equal the
//! library's to float rounding (the same sums; tested). Deterministic whatever the thread
//! count: the matrix products split only rows and columns, images and chunks accumulate in
//! order, and the column-to-image sums are per channel.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Backend, Dispatch, Flex};
use burn::tensor::Tensor;
use burn_flex::FlexTensor;
use rayon::prelude::*;

use crate::cpu::{contiguous_f32 as contiguous, f32_values as slice, flex_tensor as flex};

/// Columns of output rows `rows` of one image `[c, h, w]` for a `k x k` kernel with padding
/// `p`, stride 1: `col[(ci k + i) k + j][(y - rows.start) w + x] = image[ci][y + i - p][x + j - p]`
/// (0 outside).
fn im2col(
    x: &[f32],
    [c, h, w]: [usize; 3],
    k: usize,
    p: usize,
    rows: std::ops::Range<usize>,
    col: &mut [f32],
) {
    let y0 = rows.start;
    col.par_chunks_mut(rows.len() * w)
        .take(c * k * k)
        .enumerate()
        .for_each(|(r, dst)| {
            let (ci, i, j) = (r / (k * k), r / k % k, r % k);
            let plane = &x[ci * h * w..(ci + 1) * h * w];
            let shift = j as isize - p as isize;
            let (from, to, len) = if shift >= 0 {
                (shift as usize, 0, w.saturating_sub(shift as usize))
            } else {
                (0, (-shift) as usize, w.saturating_sub((-shift) as usize))
            };
            for (y, d) in dst.chunks_mut(w).enumerate() {
                let yy = (y0 + y) as isize + i as isize - p as isize;
                if yy < 0 || yy >= h as isize || len == 0 {
                    d.fill(0.0);
                    continue;
                }
                let row = &plane[yy as usize * w..(yy as usize + 1) * w];
                d[..to].fill(0.0);
                d[to..to + len].copy_from_slice(&row[from..from + len]);
                d[to + len..].fill(0.0);
            }
        });
}

/// The image gradient from the columns' gradient of output rows `rows` (the transpose of
/// [`im2col`]), added into `dx` (`[c, h, w]`); each channel sums its `k^2` rows in order.
fn col2im(
    dcol: &[f32],
    [c, h, w]: [usize; 3],
    k: usize,
    p: usize,
    rows: std::ops::Range<usize>,
    dx: &mut [f32],
) {
    let (y0, len_rows) = (rows.start, rows.len());
    dx.par_chunks_mut(h * w)
        .take(c)
        .enumerate()
        .for_each(|(ci, plane)| {
            for i in 0..k {
                for j in 0..k {
                    let r = (ci * k + i) * k + j;
                    let src = &dcol[r * len_rows * w..(r + 1) * len_rows * w];
                    let shift = j as isize - p as isize;
                    let (from, to, len) = if shift >= 0 {
                        (0, shift as usize, w.saturating_sub(shift as usize))
                    } else {
                        ((-shift) as usize, 0, w.saturating_sub((-shift) as usize))
                    };
                    for (y, s) in src.chunks(w).enumerate() {
                        let yy = (y0 + y) as isize + i as isize - p as isize;
                        if yy < 0 || yy >= h as isize {
                            continue;
                        }
                        let d = &mut plane[yy as usize * w..(yy as usize + 1) * w];
                        for (a, b) in d[to..to + len].iter_mut().zip(&s[from..from + len]) {
                            *a += b;
                        }
                    }
                }
            }
        });
}

/// `dst (m x n) = [dst +] lhs (m x k) * rhs (k x n)`, each operand given by its row and
/// column strides (`dst`'s columns contiguous).
fn matmul(
    [m, n, k]: [usize; 3],
    (dst, dst_rs): (&mut [f32], usize),
    accumulate: bool,
    (lhs, lhs_rs, lhs_cs): (&[f32], usize, usize),
    (rhs, rhs_rs, rhs_cs): (&[f32], usize, usize),
) {
    assert!(m == 0 || n == 0 || dst.len() >= (m - 1) * dst_rs + n);
    assert!(m == 0 || k == 0 || lhs.len() > (m - 1) * lhs_rs + (k - 1) * lhs_cs);
    assert!(n == 0 || k == 0 || rhs.len() > (k - 1) * rhs_rs + (n - 1) * rhs_cs);
    // SAFETY: the asserts above keep every index of the three operands in bounds; `dst` does
    // not alias `lhs` or `rhs` (distinct borrows).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::Rayon(rayon::current_num_threads()),
        );
    }
}

/// Floats of columns per im2col chunk: 32 MB, under the allocator's reuse threshold
/// ([`crate::cpu::keep_freed_memory`]) whatever the image size; smaller chunks made the
/// matrix products narrower and slower.
const CHUNK: usize = 1 << 23;

/// Output rows per im2col chunk of at most `budget` floats (at least one row).
fn chunk_rows(ckk: usize, w: usize, h: usize, budget: usize) -> usize {
    (budget / (ckk * w).max(1)).clamp(1, h.max(1))
}

/// `same` convolution, stride 1: `x` `[n, c, h, w]`, `weight` `[o, c, k, k]`, `bias` `[o]`
/// -> `[n, o, h, w]`.
fn forward(
    x: &[f32],
    [n, c, h, w]: [usize; 4],
    (weight, o, k): (&[f32], usize, usize),
    bias: &[f32],
    budget: usize,
) -> Vec<f32> {
    let (hw, ckk) = (h * w, c * k * k);
    let step = chunk_rows(ckk, w, h, budget);
    let mut col = vec![0f32; ckk * step * w];
    let mut out = vec![0f32; n * o * hw];
    for (img, dst) in x.chunks(c * hw).zip(out.chunks_mut(o * hw)) {
        for (plane, b) in dst.chunks_mut(hw).zip(bias) {
            plane.fill(*b);
        }
        for y0 in (0..h).step_by(step) {
            let rows = y0..(y0 + step).min(h);
            let cols = rows.len() * w;
            im2col(img, [c, h, w], k, k / 2, rows, &mut col);
            matmul(
                [o, cols, ckk],
                (&mut dst[y0 * w..], hw),
                true,
                (weight, ckk, 1),
                (&col, cols, 1),
            );
        }
    }
    out
}

/// Gradients of [`forward`] from the output gradient `g`: (input, weight, bias); the input's
/// only when `need_x`.
fn backward(
    x: &[f32],
    [n, c, h, w]: [usize; 4],
    (weight, o, k): (&[f32], usize, usize),
    g: &[f32],
    need_x: bool,
    budget: usize,
) -> (Option<Vec<f32>>, Vec<f32>, Vec<f32>) {
    let (hw, ckk) = (h * w, c * k * k);
    let step = chunk_rows(ckk, w, h, budget);
    let mut col = vec![0f32; ckk * step * w];
    let mut dw = vec![0f32; o * ckk];
    let mut dx = need_x.then(|| vec![0f32; n * c * hw]);
    let mut first = true;
    for (b, (img, gb)) in x.chunks(c * hw).zip(g.chunks(o * hw)).enumerate() {
        for y0 in (0..h).step_by(step) {
            let rows = y0..(y0 + step).min(h);
            let cols = rows.len() * w;
            im2col(img, [c, h, w], k, k / 2, rows.clone(), &mut col);
            // dW += G (o x cols) * col^T (cols x ckk).
            matmul(
                [o, ckk, cols],
                (&mut dw, ckk),
                !first,
                (&gb[y0 * w..], hw, 1),
                (&col, 1, cols),
            );
            first = false;
            if let Some(dx) = dx.as_mut() {
                // dcol = W^T (ckk x o) * G (o x cols), then back onto the image.
                matmul(
                    [ckk, cols, o],
                    (&mut col, cols),
                    false,
                    (weight, 1, ckk),
                    (&gb[y0 * w..], hw, 1),
                );
                let img_dx = &mut dx[b * c * hw..(b + 1) * c * hw];
                col2im(&col, [c, h, w], k, k / 2, rows, img_dx);
            }
        }
    }
    let mut db = vec![0f32; o];
    for gb in g.chunks(o * hw) {
        for (d, plane) in db.iter_mut().zip(gb.chunks(hw)) {
            *d += sum(plane);
        }
    }
    (dx, dw, db)
}

/// Sum in 16 interleaved partial sums (vectorised; the same order every time).
fn sum(v: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let mut chunks = v.chunks_exact(16);
    for c in &mut chunks {
        for (a, x) in acc.iter_mut().zip(c) {
            *a += x;
        }
    }
    acc.iter().sum::<f32>() + chunks.remainder().iter().sum::<f32>()
}

fn dims4(s: &[usize]) -> [usize; 4] {
    [s[0], s[1], s[2], s[3]]
}

/// The operation on the CPU backend and its autodiff wrapper.
#[backend_extension(Flex, Autodiff)]
pub trait SameConv: Backend {
    /// `same` convolution, stride 1, odd square kernel: `x` `[N, C, H, W]`, `weight`
    /// `[O, C, K, K]`, `bias` `[O]` -> `[N, O, H, W]`.
    fn same_conv(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
}

fn flex_forward(x: &FlexTensor, weight: &FlexTensor, bias: &FlexTensor) -> FlexTensor {
    let ((xv, xs), (wv, ws), (bv, _)) = (contiguous(x), contiguous(weight), contiguous(bias));
    let [n, _, h, w] = dims4(&xs);
    let (o, k) = (ws[0], ws[2]);
    let out = forward(
        slice(&xv),
        dims4(&xs),
        (slice(&wv), o, k),
        slice(&bv),
        CHUNK,
    );
    flex(out, vec![n, o, h, w])
}

impl SameConv for Flex {
    fn same_conv(x: FlexTensor, weight: FlexTensor, bias: FlexTensor) -> FlexTensor {
        flex_forward(&x, &weight, &bias)
    }
}

#[derive(Debug)]
struct SameConvBackward;

impl Backward<Flex, 3> for SameConvBackward {
    type State = (FlexTensor, FlexTensor);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let g = grads.consume::<Flex>(&ops.node);
        let (x, weight) = ops.state;
        let ((xv, xs), (wv, ws), (gv, _)) = (contiguous(&x), contiguous(&weight), contiguous(&g));
        let need_x = node_x.is_some();
        let (dx, dw, db) = backward(
            slice(&xv),
            dims4(&xs),
            (slice(&wv), ws[0], ws[2]),
            slice(&gv),
            need_x,
            CHUNK,
        );
        if let (Some(node), Some(dx)) = (node_x, dx) {
            grads.register::<Flex>(node.id, flex(dx, xs));
        }
        if let Some(node) = node_w {
            grads.register::<Flex>(node.id, flex(dw, ws.clone()));
        }
        if let Some(node) = node_b {
            grads.register::<Flex>(node.id, flex(db, vec![ws[0]]));
        }
    }
}

impl<C: CheckpointStrategy> SameConv for Autodiff<Flex, C> {
    fn same_conv(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        match SameConvBackward
            .prepare::<C>([x.node(), weight.node(), bias.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let out = flex_forward(x.primitive(), weight.primitive(), bias.primitive());
                prep.finish((x.into_primitive(), weight.into_primitive()), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(flex_forward(
                x.primitive(),
                weight.primitive(),
                bias.primitive(),
            )),
        }
    }
}

/// PyTorch's `conv2d(x, weight, bias, stride=1, padding=k // 2)` for an odd square kernel on
/// the CPU (`flex`) device, with or without autodiff.
///
/// # Shapes
/// `x`: `[N, C, H, W]`, `weight`: `[O, C, K, K]`, `bias`: `[O]` -> `[N, O, H, W]`
pub fn conv2d_same(x: Tensor<4>, weight: Tensor<4>, bias: Tensor<1>) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as SameConv>::same_conv(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::max_abs_diff as max_abs;
    use burn::tensor::module::conv2d;
    use burn::tensor::ops::ConvOptions;
    use burn::tensor::{Device, Distribution};

    #[test]
    fn the_im2col_convolution_equals_the_library_in_values_and_gradients() {
        for autodiff in [false, true] {
            let dev = if autodiff {
                Device::flex().autodiff()
            } else {
                Device::flex()
            };
            for (n, c, o, k, h, w) in [(2, 3, 4, 5, 9, 11), (1, 2, 3, 5, 4, 3), (3, 4, 2, 3, 6, 1)]
            {
                let x0 = Tensor::<4>::random([n, c, h, w], Distribution::Normal(0.0, 1.0), &dev);
                let w0 = Tensor::<4>::random([o, c, k, k], Distribution::Normal(0.0, 0.3), &dev);
                let b0 = Tensor::<1>::random([o], Distribution::Normal(0.0, 1.0), &dev);
                let track = |t: Tensor<4>| if autodiff { t.require_grad() } else { t };
                let (xa, wa, xb, wb) = (track(x0.clone()), track(w0.clone()), track(x0), track(w0));
                let (ba, bb) = if autodiff {
                    (b0.clone().require_grad(), b0.require_grad())
                } else {
                    (b0.clone(), b0)
                };
                let ya = conv2d_same(xa.clone(), wa.clone(), ba.clone());
                let yb = conv2d(
                    xb.clone(),
                    wb.clone(),
                    Some(bb.clone()),
                    ConvOptions::new([1, 1], [k / 2, k / 2], [1, 1], 1),
                );
                let (e, s) = max_abs(ya.clone(), yb.clone());
                assert!(
                    e <= 1e-5 * s.max(1.0),
                    "values {n}x{c}x{h}x{w} k {k}: {e} of {s}"
                );
                if !autodiff {
                    continue;
                }
                let g = Tensor::<4>::random(ya.dims(), Distribution::Normal(0.0, 1.0), &dev);
                let (ga, gb) = ((ya * g.clone()).sum().backward(), (yb * g).sum().backward());
                let (e, s) = max_abs(xa.grad(&ga).unwrap(), xb.grad(&gb).unwrap());
                assert!(e <= 1e-5 * s.max(1.0), "input gradient k {k}: {e} of {s}");
                let (e, s) = max_abs(wa.grad(&ga).unwrap(), wb.grad(&gb).unwrap());
                assert!(e <= 1e-5 * s.max(1.0), "weight gradient k {k}: {e} of {s}");
                let (e, s) = max_abs(
                    ba.grad(&ga).unwrap().reshape([1, 1, 1, o]),
                    bb.grad(&gb).unwrap().reshape([1, 1, 1, o]),
                );
                assert!(e <= 1e-5 * s.max(1.0), "bias gradient k {k}: {e} of {s}");
            }
        }
    }

    #[test]
    fn chunks_of_rows_give_the_whole_images_result() {
        let (n, c, o, k, h, w) = (2, 3, 4, 5, 9, 7);
        let v = |len: usize, s: u32| -> Vec<f32> {
            (0..len)
                .map(|i| {
                    ((i as u32).wrapping_mul(2654435761).wrapping_add(s) >> 8) as f32 / 1.6e7 - 0.5
                })
                .collect()
        };
        let (x, wt, b, g) = (
            v(n * c * h * w, 1),
            v(o * c * k * k, 2),
            v(o, 3),
            v(n * o * h * w, 4),
        );
        let whole = forward(&x, [n, c, h, w], (&wt, o, k), &b, usize::MAX);
        let gw = backward(&x, [n, c, h, w], (&wt, o, k), &g, true, usize::MAX);
        // 1, 2 and 4 output rows per chunk.
        for rows in [1, 2, 4] {
            let budget = rows * c * k * k * w;
            let y = forward(&x, [n, c, h, w], (&wt, o, k), &b, budget);
            let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(p, q)| (p - q).abs() <= 1e-4);
            assert!(close(&y, &whole), "forward, {rows} rows per chunk");
            let gr = backward(&x, [n, c, h, w], (&wt, o, k), &g, true, budget);
            assert!(
                close(gr.0.as_ref().unwrap(), gw.0.as_ref().unwrap()),
                "input gradient"
            );
            assert!(
                close(&gr.1, &gw.1),
                "weight gradient, {rows} rows per chunk"
            );
            assert_eq!(gr.2, gw.2, "bias gradient");
        }
    }

    #[test]
    fn an_untracked_input_gets_no_gradient_but_the_weight_does() {
        let dev = Device::flex().autodiff();
        let x = Tensor::<4>::random([1, 2, 5, 6], Distribution::Default, &dev);
        let w = Tensor::<4>::random([3, 2, 5, 5], Distribution::Default, &dev).require_grad();
        let b = Tensor::<1>::zeros([3], &dev).require_grad();
        let g = conv2d_same(x.clone(), w.clone(), b.clone())
            .sum()
            .backward();
        assert!(x.grad(&g).is_none());
        assert_eq!(w.grad(&g).unwrap().dims(), [3, 2, 5, 5]);
        // d(sum)/d(bias) = number of output pixels.
        let db = b
            .grad(&g)
            .unwrap()
            .into_data()
            .try_into_vec::<f32>()
            .unwrap();
        assert_eq!(db, vec![30.0; 3]);
    }
}
