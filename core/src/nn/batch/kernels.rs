//! The batched kernels: every value is a [`Lanes`] of 16 samples, so each operation is one
//! vector operation across the batch.
//!
//! Each kernel is a generic body (`#[inline(always)]`, `FUSED` = multiply-adds fused) that
//! [`simd_fn!`] compiles three times: for AVX-512F with FMA, for AVX2 with FMA (both with
//! `FUSED`, picked at run time) and for the baseline target without (a fused multiply-add
//! without the FMA instruction is a slow library call). No intrinsics: the `[f32; 16]`
//! loops vectorise to one zmm (or two ymm) operation, and `f32::mul_add` becomes `vfmadd`.
//! (The exception is the max pool's `vmaxps`, written as AVX intrinsics: see
//! `max_assign`.)

// Lane loops index several arrays by the same lane; iterator chains of four slices say less.
#![allow(clippy::needless_range_loop)]

use super::super::Shape;
use super::super::kernels::conv::Taps;
use super::super::kernels::elu::elu_with;
use super::super::kernels::{Store, mul_add};
use super::layout::{LaneLayout, OB};
use super::{LANES, Lanes, madd, winograd};

/// An instruction set the kernels are compiled for, known to be present on this CPU: made
/// only by [`Isa::detect`], [`Isa::avx2`] (after their run-time checks) or as
/// [`Isa::PORTABLE`], so that safe code cannot select instructions the CPU lacks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Isa(Level);

/// The sets themselves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Level {
    /// AVX-512F with FMA: one zmm register per [`Lanes`].
    Avx512,
    /// AVX2 with FMA: two ymm registers per [`Lanes`].
    Avx2,
    /// The build's baseline (SSE2 on x86-64), multiplies and adds separate.
    Portable,
}

impl Isa {
    /// The build's baseline, on every CPU.
    pub const PORTABLE: Isa = Isa(Level::Portable);

    /// The widest set this CPU has (checked at run time): AVX-512F with FMA, AVX2 with FMA,
    /// or the baseline.
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma") {
                return Isa(Level::Avx512);
            }
        }
        Isa::avx2().unwrap_or(Isa::PORTABLE)
    }

    /// AVX2 with FMA, if this CPU has them (for comparisons between the builds).
    pub fn avx2() -> Option<Isa> {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                return Some(Isa(Level::Avx2));
            }
        }
        None
    }

    /// `"avx512"`, `"avx2"` or `"portable"`.
    pub const fn name(self) -> &'static str {
        match self.0 {
            Level::Avx512 => "avx512",
            Level::Avx2 => "avx2",
            Level::Portable => "portable",
        }
    }
}

/// Defines `fn $name(isa, args..)` running the generic body `$body::<FUSED>` compiled for
/// `isa` (module docs).
macro_rules! simd_fn {
    ($(#[$doc:meta])* fn $name:ident($($a:ident: $t:ty),* $(,)?) $(-> $r:ty)? = $body:ident;) => {
        $(#[$doc])*
        #[allow(clippy::too_many_arguments)]
        pub(super) fn $name(isa: Isa, $($a: $t),*) $(-> $r)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,fma")]
                #[allow(clippy::too_many_arguments)]
                fn avx512($($a: $t),*) $(-> $r)? { $body::<true>($($a),*) }
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                fn avx2($($a: $t),*) $(-> $r)? { $body::<true>($($a),*) }
                match isa.0 {
                    // SAFETY: calling code compiled for a target feature is sound exactly
                    // when the CPU has it. An `Isa` holding `Avx512` or `Avx2` is only made
                    // by `Isa::detect` and `Isa::avx2`, after `is_x86_feature_detected!`
                    // found those features (its field is private).
                    #[allow(unsafe_code)]
                    Level::Avx512 => return unsafe { avx512($($a),*) },
                    // SAFETY: as above.
                    #[allow(unsafe_code)]
                    Level::Avx2 => return unsafe { avx2($($a),*) },
                    Level::Portable => {}
                }
            }
            let _ = isa;
            $body::<false>($($a),*)
        }
    };
}

/// The element-wise map of a padded copy.
#[derive(Clone, Copy)]
pub(crate) enum LaneMap<'c> {
    Identity,
    Elu,
    Affine {
        a: f32,
        b: f32,
    },
    /// `elu(v * coeffs[c] + coeffs[C + c])`, coefficients per sample.
    NormElu {
        coeffs: &'c [Lanes],
    },
}

simd_fn! {
    /// `dst = pad(map(x))` for `layout` (`x` holds `layout.shape` values, `dst` at least
    /// `layout.len()`; checked by the caller).
    fn pad_map(x: &[Lanes], layout: LaneLayout, dst: &mut [Lanes], map: LaneMap<'_>) = pad_map_body;
}

#[inline(always)]
fn pad_map_body<const FUSED: bool>(x: &[Lanes], layout: LaneLayout, dst: &mut [Lanes], map: LaneMap<'_>) {
    map_rows::<FUSED>(
        x,
        layout,
        map,
        PaddedSink {
            dst,
            stride: layout.stride(),
        },
    );
}

/// Where [`map_rows`] puts each padded row: a trait with `#[inline(always)]` methods rather
/// than a closure, which LLVM may leave out of line and so compile without AVX.
trait RowSink {
    /// Takes padded row `r`.
    fn put(&mut self, r: usize, row: &[Lanes]);
}

/// Rows stored as they are: the padded input.
struct PaddedSink<'d> {
    dst: &'d mut [Lanes],
    stride: usize,
}

impl RowSink for PaddedSink<'_> {
    #[inline(always)]
    fn put(&mut self, r: usize, row: &[Lanes]) {
        self.dst[r * self.stride..][..self.stride].copy_from_slice(row);
    }
}

/// Rows transformed: Winograd's input.
struct WinogradSink<'u, const FUSED: bool> {
    u: &'u mut [Lanes],
    rows: usize,
}

impl<const FUSED: bool> RowSink for WinogradSink<'_, FUSED> {
    #[inline(always)]
    fn put(&mut self, r: usize, row: &[Lanes]) {
        winograd::transform_row::<FUSED>(row, r, self.rows, self.u);
    }
}

simd_fn! {
    /// [`pad_map`] then Winograd step 1 ([`winograd`]) row by row, for a convolution by
    /// Winograd (halo 1): `u` receives the transformed input; the padded input itself is
    /// never stored.
    fn pad_map_winograd(x: &[Lanes], layout: LaneLayout, u: &mut [Lanes], map: LaneMap<'_>) = pad_map_winograd_body;
}

#[inline(always)]
fn pad_map_winograd_body<const FUSED: bool>(x: &[Lanes], layout: LaneLayout, u: &mut [Lanes], map: LaneMap<'_>) {
    let rows = layout.shape.c * layout.shape.h;
    map_rows::<FUSED>(x, layout, map, WinogradSink::<FUSED> { u, rows });
}

/// Calls `sink.put(r, padded)` with each padded row `r` of `pad(map(x))` in turn, built in a
/// buffer on the stack of [`MAX_ROW`] values (`forward_batch` refuses wider networks).
#[inline(always)]
fn map_rows<const FUSED: bool>(x: &[Lanes], layout: LaneLayout, map: LaneMap<'_>, sink: impl RowSink) {
    // One loop per map, so that each inner loop is straight vector code.
    match map {
        LaneMap::Identity => pad_rows(x, layout, sink, |_, v| v),
        LaneMap::Elu => pad_rows(x, layout, sink, |_, v| v.map(elu_with::<FUSED>)),
        LaneMap::Affine { a, b } => pad_rows(x, layout, sink, |_, v| v.map(|u| mul_add::<FUSED>(u, a, b))),
        LaneMap::NormElu { coeffs } => {
            let c = layout.shape.c;
            pad_rows(x, layout, sink, |ch, v| {
                let (a, b) = (&coeffs[ch], &coeffs[c + ch]);
                let mut r = Lanes::ZERO;
                for l in 0..LANES {
                    r.0[l] = elu_with::<FUSED>(mul_add::<FUSED>(v.0[l], a.0[l], b.0[l]));
                }
                r
            })
        }
    }
}

/// The most columns the batched kernels take.
pub(crate) const MAX_NODES: usize = 256;

/// The longest padded row [`map_rows`] builds: [`MAX_NODES`] plus twice the widest halo.
const MAX_ROW: usize = MAX_NODES + 2 * MAX_HALO;

/// `sink(r, pad(f(channel, x_r)))` row by row for `layout` (rows of at most [`MAX_ROW`]
/// values; the caller checks).
#[inline(always)]
fn pad_rows(x: &[Lanes], layout: LaneLayout, mut sink: impl RowSink, f: impl Fn(usize, Lanes) -> Lanes) {
    let Shape { c, h, w } = layout.shape;
    let (halo, stride) = (layout.halo, layout.stride());
    let mut buf = [Lanes::ZERO; MAX_ROW];
    let row = &mut buf[..stride.min(MAX_ROW)];
    let w = w.min(row.len().saturating_sub(2 * halo));
    zero_halos(row, halo, w);
    for ch in 0..c {
        for y in 0..h {
            let src = &x[(ch * h + y) * layout.shape.w..][..w];
            for (d, s) in row[halo..halo + w].iter_mut().zip(src) {
                *d = f(ch, *s);
            }
            sink.put(ch * h + y, row);
        }
    }
}

/// Zeros the `halo` values each side of a padded row of `w` values. A copy, not `fill`:
/// LLVM vectorises a fill of 16-float values across values, with scatter stores.
#[inline(always)]
fn zero_halos(row: &mut [Lanes], halo: usize, w: usize) {
    const ZEROS: [Lanes; MAX_HALO] = [Lanes::ZERO; MAX_HALO];
    let halo = halo.min(MAX_HALO);
    row[..halo].copy_from_slice(&ZEROS[..halo]);
    row[halo + w..][..halo].copy_from_slice(&ZEROS[..halo]);
}

/// The widest halo (the largest dilation) the batched kernels take.
pub(crate) const MAX_HALO: usize = 8;

/// `max(a, b)` lane by lane (the other operand where one is NaN: the batched engine does not
/// promise PyTorch's NaN propagation).
///
/// With `FUSED` (the AVX2 and AVX-512 builds) as two AVX `vmaxps`: written as a loop, LLVM
/// vectorises the pooling loops across values with gathers and scatters (3x slower).
#[inline(always)]
#[allow(
    clippy::multiple_unsafe_ops_per_block,
    reason = "the loads, maxima and stores of the two halves share one justification"
)]
fn max_assign<const FUSED: bool>(a: &mut Lanes, b: &Lanes) {
    #[cfg(target_arch = "x86_64")]
    if FUSED {
        use core::arch::x86_64::{_mm256_loadu_ps, _mm256_max_ps, _mm256_storeu_ps};
        let (pa, pb) = (a.0.as_mut_ptr(), b.0.as_ptr());
        // SAFETY: `FUSED` code is only compiled into the AVX2 and AVX-512 builds of a kernel
        // (`simd_fn!`), which run only after `Isa::detect` found AVX2 (AVX-512F implies it);
        // each pointer is to 16 f32 values, read and written as two unaligned groups of 8.
        #[allow(unsafe_code)]
        unsafe {
            for half in [0, 8] {
                let m = _mm256_max_ps(_mm256_loadu_ps(pa.add(half)), _mm256_loadu_ps(pb.add(half)));
                _mm256_storeu_ps(pa.add(half), m);
            }
        }
        return;
    }
    for (x, &y) in a.0.iter_mut().zip(&b.0) {
        *x = x.max(y);
    }
}

simd_fn! {
    /// The 5 x 5 max pool (stride 1, padding 2 as -inf) of `x` (`layout.shape`) into `dst`
    /// padded by `layout`; `row` holds at least `w + 4` values.
    fn max_pool5x5_padded(x: &[Lanes], layout: LaneLayout, row: &mut [Lanes], dst: &mut [Lanes]) = max_pool_body;
}

#[inline(always)]
fn max_pool_body<const FUSED: bool>(x: &[Lanes], layout: LaneLayout, row: &mut [Lanes], dst: &mut [Lanes]) {
    let Shape { c, h, w } = layout.shape;
    let (halo, stride) = (layout.halo, layout.stride());
    // Column maxima with two -inf columns each side, so the row pass has a fixed window.
    let row = &mut row[..w + 4];
    let low = Lanes([f32::NEG_INFINITY; LANES]);
    row[..2].copy_from_slice(&[low; 2]);
    row[w + 2..].copy_from_slice(&[low; 2]);
    for ch in 0..c {
        let plane = &x[ch * h * w..][..h * w];
        for y in 0..h {
            // Rows y - 2 ..= y + 2 inside the image.
            let (y0, y1) = (y.saturating_sub(2), (y + 3).min(h));
            let cols = &mut row[2..w + 2];
            cols.copy_from_slice(&plane[y0 * w..][..w]);
            for yy in y0 + 1..y1 {
                for (m, v) in cols.iter_mut().zip(&plane[yy * w..][..w]) {
                    max_assign::<FUSED>(m, v);
                }
            }
            let out = &mut dst[(ch * h + y) * stride..][..stride];
            zero_halos(out, halo, w);
            // Five passes of whole rows (contiguous, so they vectorise along the row).
            let inner = &mut out[halo..halo + w];
            inner.copy_from_slice(&row[..w]);
            for k in 1..5 {
                for (o, v) in inner.iter_mut().zip(&row[k..k + w]) {
                    max_assign::<FUSED>(o, v);
                }
            }
        }
    }
}

/// The most channels [`norm_coefficients`] takes (`2 ngf` for ngf up to 64).
pub(crate) const MAX_NORM_CHANNELS: usize = 128;

simd_fn! {
    /// InstanceNorm++ coefficients per sample (`nn::kernels::norm`'s formula): `coeffs[c] =
    /// a_c`, `coeffs[C + c] = b_c`; `alpha`, `gamma`, `beta` widened, `C` long.
    fn norm_coefficients(x: &[Lanes], shape: Shape, alpha: &[f32], gamma: &[f32], beta: &[f32], coeffs: &mut [Lanes]) = norm_body;
}

#[inline(always)]
fn norm_body<const FUSED: bool>(
    x: &[Lanes],
    shape: Shape,
    alpha: &[f32],
    gamma: &[f32],
    beta: &[f32],
    coeffs: &mut [Lanes],
) {
    // The statistics in f64 (a few hundred values per channel: f32 sums would carry errors of
    // 1e-6 relative into every later layer), rounded to f32 once as coefficients.
    let c = shape.c;
    let n = shape.h * shape.w;
    let inv_n = 1.0 / n as f64;
    let (mean, var) = coeffs[..2 * c].split_at_mut(c);
    let mut means = [[0f64; LANES]; MAX_NORM_CHANNELS];
    let mut vars = [[0f64; LANES]; MAX_NORM_CHANNELS];
    for (ch, plane) in x.chunks_exact(n).take(c).enumerate() {
        let mut s = [0f64; LANES];
        for p in plane {
            for l in 0..LANES {
                s[l] += f64::from(p.0[l]);
            }
        }
        let mu = s.map(|v| v * inv_n);
        let mut q = [0f64; LANES];
        for p in plane {
            for l in 0..LANES {
                let d = f64::from(p.0[l]) - mu[l];
                q[l] = if FUSED { d.mul_add(d, q[l]) } else { q[l] + d * d };
            }
        }
        means[ch] = mu;
        vars[ch] = q.map(|v| v * inv_n);
    }
    let mut mm = [0f64; LANES];
    for m in &means[..c] {
        for l in 0..LANES {
            mm[l] += m[l];
        }
    }
    let mm = mm.map(|v| v / c as f64);
    let mut vm = [0f64; LANES];
    for m in &means[..c] {
        for l in 0..LANES {
            let d = m[l] - mm[l];
            vm[l] += d * d;
        }
    }
    let vm = vm.map(|v| v / (c as f64 - 1.0));
    let eps = f64::from(crate::arch::NORM_EPS_F32);
    for k in 0..c {
        let (g, al, be) = (f64::from(gamma[k]), f64::from(alpha[k]), f64::from(beta[k]));
        for l in 0..LANES {
            let mu = means[k][l];
            let a = g / (vars[k][l] + eps).sqrt();
            let standardised = (mu - mm[l]) / (vm[l] + eps).sqrt();
            mean[k].0[l] = a as f32;
            var[k].0[l] = ((be - mu * a) + standardised * (g * al)) as f32;
        }
    }
}

simd_fn! {
    /// Winograd step 1 ([`winograd`]): the transformed input `u` of the padded input `p`.
    fn winograd_input(p: &[Lanes], layout: LaneLayout, u: &mut [Lanes]) = winograd_input_body;
}

#[inline(always)]
fn winograd_input_body<const FUSED: bool>(p: &[Lanes], layout: LaneLayout, u: &mut [Lanes]) {
    winograd::transform_input::<FUSED>(p, layout, u);
}

simd_fn! {
    /// Winograd steps 2 and 3 ([`winograd`]): `out (+)= conv(p)` from the transformed input.
    fn winograd_conv(u: &[Lanes], shape: Shape, wt: &[f32], bias: &[f32], c_out: usize, store: Store, m: &mut [Lanes], out: &mut [Lanes]) = winograd_conv_body;
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn winograd_conv_body<const FUSED: bool>(
    u: &[Lanes],
    shape: Shape,
    wt: &[f32],
    bias: &[f32],
    c_out: usize,
    store: Store,
    m: &mut [Lanes],
    out: &mut [Lanes],
) {
    winograd::convolve::<FUSED>(u, shape, wt, bias, c_out, store, m, out);
}

simd_fn! {
    /// `x = elu(x)`.
    fn elu_in_place(x: &mut [Lanes]) = elu_body;
}

#[inline(always)]
fn elu_body<const FUSED: bool>(x: &mut [Lanes]) {
    for v in x {
        for l in 0..LANES {
            v.0[l] = elu_with::<FUSED>(v.0[l]);
        }
    }
}

simd_fn! {
    /// `x += t`.
    fn add(x: &mut [Lanes], t: &[Lanes]) = add_body;
}

#[inline(always)]
fn add_body<const FUSED: bool>(x: &mut [Lanes], t: &[Lanes]) {
    for (a, b) in x.iter_mut().zip(t) {
        for l in 0..LANES {
            a.0[l] += b.0[l];
        }
    }
}

simd_fn! {
    /// `x = x / sigma`.
    fn divide(x: &mut [Lanes], sigma: f32) = divide_body;
}

#[inline(always)]
fn divide_body<const FUSED: bool>(x: &mut [Lanes], sigma: f32) {
    for v in x {
        for l in 0..LANES {
            v.0[l] /= sigma;
        }
    }
}

simd_fn! {
    /// `dst += upsample_bilinear(src)` from `shape` to `[c, h_out, w_out]`, aligned corners
    /// (`nn::kernels::upsample`'s source positions).
    fn upsample_add(src: &[Lanes], shape: Shape, h_out: usize, w_out: usize, dst: &mut [Lanes]) = upsample_body;
}

#[inline(always)]
fn upsample_body<const FUSED: bool>(src: &[Lanes], shape: Shape, h_out: usize, w_out: usize, dst: &mut [Lanes]) {
    let Shape { h, w, .. } = shape;
    let (sy, sx) = (
        super::super::kernels::upsample::scale(h, h_out),
        super::super::kernels::upsample::scale(w, w_out),
    );
    for (plane, out_plane) in src.chunks_exact(h * w).zip(dst.chunks_exact_mut(h_out * w_out)) {
        for (oy, out_row) in out_plane.chunks_exact_mut(w_out).enumerate() {
            let (y0, y1, ly1) = super::super::kernels::upsample::source(sy, oy, h);
            let ly0 = 1.0 - ly1;
            let (r0, r1) = (&plane[y0 * w..][..w], &plane[y1 * w..][..w]);
            for (ox, d) in out_row.iter_mut().enumerate() {
                let (x0, x1, lx1) = super::super::kernels::upsample::source(sx, ox, w);
                let lx0 = 1.0 - lx1;
                for l in 0..LANES {
                    let top = r0[x0].0[l] * lx0 + r0[x1].0[l] * lx1;
                    let bottom = r1[x0].0[l] * lx0 + r1[x1].0[l] * lx1;
                    d.0[l] += top * ly0 + bottom * ly1;
                }
            }
        }
    }
}

simd_fn! {
    /// The 2 x 2 mean pool of `x` (`shape`, h and w even) stored into `out` by `store`.
    fn mean_pool2x2(x: &[Lanes], shape: Shape, store: Store, out: &mut [Lanes]) = mean_pool_body;
}

#[inline(always)]
fn mean_pool_body<const FUSED: bool>(x: &[Lanes], shape: Shape, store: Store, out: &mut [Lanes]) {
    let Shape { c, h, w } = shape;
    let (ho, wo) = (h / 2, w / 2);
    for ch in 0..c {
        for i in 0..ho {
            let r0 = &x[(ch * h + 2 * i) * w..][..w];
            let r1 = &x[(ch * h + 2 * i + 1) * w..][..w];
            let o = &mut out[(ch * ho + i) * wo..][..wo];
            for (j, d) in o.iter_mut().enumerate() {
                for l in 0..LANES {
                    let v = (r0[2 * j].0[l] + r0[2 * j + 1].0[l] + r1[2 * j].0[l] + r1[2 * j + 1].0[l]) * 0.25;
                    match store {
                        Store::Write => d.0[l] = v,
                        Store::Add => d.0[l] += v,
                    }
                }
            }
        }
    }
}

/// Output columns per block of the convolution.
const CB: usize = 4;

/// The geometry of one batched convolution.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ConvGeometry {
    /// The padded input.
    pub(crate) layout: LaneLayout,
    /// Kernel size and dilation.
    pub(crate) taps: Taps,
    /// Output channels.
    pub(crate) c_out: usize,
}

/// Writes PyTorch-layout weights `[c_out, c_in, k, k]` into the layout [`conv`] reads:
/// blocks of [`OB`] output channels `[c_out / OB][c_in][k k][OB]` (a tap's weights for the
/// block adjacent), then the remaining channels as they are. `dst` holds `c_out per_oc`
/// values, `per_oc = c_in k k`.
pub(crate) fn pack_weights(weight: impl Fn(usize) -> f32, c_out: usize, per_oc: usize, dst: &mut [f32]) {
    let blocks = c_out / OB;
    for b in 0..blocks {
        for t in 0..per_oc {
            for o in 0..OB {
                dst[(b * per_oc + t) * OB + o] = weight((b * OB + o) * per_oc + t);
            }
        }
    }
    let rest = blocks * OB * per_oc;
    for (i, v) in dst[rest..c_out * per_oc].iter_mut().enumerate() {
        *v = weight(rest + i);
    }
}

simd_fn! {
    /// `out[o][y][x] (+)= bias[o] + sum_{i, ky, kx} w[o][i][ky][kx] p[i][y + ..][x + ..]`:
    /// the convolution of the padded input `p` (`g.layout`), weights packed by
    /// [`pack_weights`], `bias` empty or `c_out` long; sizes checked by the caller.
    fn conv(p: &[Lanes], g: ConvGeometry, weight: &[f32], bias: &[f32], store: Store, out: &mut [Lanes]) = conv_body;
}

#[inline(always)]
fn conv_body<const FUSED: bool>(
    p: &[Lanes],
    g: ConvGeometry,
    weight: &[f32],
    bias: &[f32],
    store: Store,
    out: &mut [Lanes],
) {
    match g.taps {
        Taps::One => conv_taps::<FUSED, 1>(p, g, weight, bias, store, out),
        Taps::Three { .. } => conv_taps::<FUSED, 3>(p, g, weight, bias, store, out),
    }
}

#[inline(always)]
fn conv_taps<const FUSED: bool, const K: usize>(
    p: &[Lanes],
    g: ConvGeometry,
    weight: &[f32],
    bias: &[f32],
    store: Store,
    out: &mut [Lanes],
) {
    let per_oc = g.layout.shape.c * K * K;
    let mut oc = 0;
    while oc + OB <= g.c_out {
        conv_block::<FUSED, OB, K>(p, g, &weight[oc * per_oc..][..OB * per_oc], bias, store, out, oc);
        oc += OB;
    }
    while oc < g.c_out {
        conv_block::<FUSED, 1, K>(p, g, &weight[oc * per_oc..][..per_oc], bias, store, out, oc);
        oc += 1;
    }
}

/// Output channels `oc0 .. oc0 + O` of [`conv`] (their packed weights `wt`), every row, in
/// column blocks of [`CB`] (then single columns).
#[inline(always)]
fn conv_block<const FUSED: bool, const O: usize, const K: usize>(
    p: &[Lanes],
    g: ConvGeometry,
    wt: &[f32],
    bias: &[f32],
    store: Store,
    out: &mut [Lanes],
    oc0: usize,
) {
    let Shape { h, w, .. } = g.layout.shape;
    for y in 0..h {
        let mut x0 = 0;
        while x0 + CB <= w {
            let acc = tile::<FUSED, O, CB, K>(p, g, wt, bias, oc0, y, x0);
            put(&acc, store, out, g, oc0, y, x0);
            x0 += CB;
        }
        while x0 < w {
            let acc = tile::<FUSED, O, 1, K>(p, g, wt, bias, oc0, y, x0);
            put(&acc, store, out, g, oc0, y, x0);
            x0 += 1;
        }
    }
}

/// Stores a tile of `O` channels x `C` columns at row `y`, column `x0`.
#[inline(always)]
fn put<const O: usize, const C: usize>(
    acc: &[[Lanes; C]; O],
    store: Store,
    out: &mut [Lanes],
    g: ConvGeometry,
    oc0: usize,
    y: usize,
    x0: usize,
) {
    let Shape { h, w, .. } = g.layout.shape;
    for (o, a) in acc.iter().enumerate() {
        let dst = &mut out[((oc0 + o) * h + y) * w + x0..][..C];
        for (dv, av) in dst.iter_mut().zip(a) {
            match store {
                Store::Write => *dv = *av,
                Store::Add => *dv = dv.add(av),
            }
        }
    }
}

/// The accumulators of `O` output channels from `oc0` x `C` columns from `x0` at row `y`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tile<const FUSED: bool, const O: usize, const C: usize, const K: usize>(
    p: &[Lanes],
    g: ConvGeometry,
    wt: &[f32],
    bias: &[f32],
    oc0: usize,
    y: usize,
    x0: usize,
) -> [[Lanes; C]; O] {
    let Shape { c: c_in, h, .. } = g.layout.shape;
    let reach = g.taps.reach();
    let d = reach.max(1);
    let stride = g.layout.stride();
    // Column of the padded row read by output column x and tap kx: x + off + kx d.
    let off = g.layout.halo - reach;
    let span = C + (K - 1) * d;
    let mut acc = [[Lanes::ZERO; C]; O];
    for (o, a) in acc.iter_mut().enumerate() {
        let b = bias.get(oc0 + o).copied().unwrap_or(0.0);
        *a = [Lanes([b; LANES]); C];
    }
    for (ic, w_ic) in wt.chunks_exact(K * K * O).enumerate().take(c_in) {
        for ky in 0..K {
            // The input row, skipped when it lies above or below the image (zeros).
            let iy = (y + ky * d).wrapping_sub(reach);
            if iy >= h {
                continue;
            }
            let win = &p[(ic * h + iy) * stride + x0 + off..][..span];
            for kx in 0..K {
                let mut v = [Lanes::ZERO; C];
                v.copy_from_slice(&win[kx * d..kx * d + C]);
                let w_tap = &w_ic[(ky * K + kx) * O..][..O];
                for (a, &wv) in acc.iter_mut().zip(w_tap) {
                    for (ac, vc) in a.iter_mut().zip(&v) {
                        madd::<FUSED>(ac, vc, wv);
                    }
                }
            }
        }
    }
    acc
}
