//! The steps of the NCSNv2 forward pass, written once over an [`Engine`].
//!
//! An engine stores a tensor of shape `[c, h, w]` as `c * h * w` elements of its own type
//! `E` and implements the primitive steps on them: the padded copy of a convolution's input
//! with an element-wise map fused in, the 5 x 5 max pool into that copy, the convolution
//! (with its fused sum or mean pool), ELU, a sum, bilinear upsampling and the final
//! division by sigma. The blocks of the network (residual blocks, RCUs, CRP) are built from
//! those steps here, and [`Ncsnv2::run`](super::Ncsnv2) strings the blocks together, so the
//! network's structure is written down once for every engine:
//!
//! - the single-sample engine of [`Ncsnv2::forward`](super::Ncsnv2::forward): `E = f32`, the
//!   bit-exact kernels the firmware runs;
//! - the batched host engine (`nn::batch`, feature `host-simd`): `E` holds one value of 16
//!   samples, so every step vectorises across the batch.

use super::kernels::Store;
use super::kernels::conv::Pool;
use super::resolved::{Conv, Norm, Rcu, Refine, ResBlock};
use super::{NnError, Shape};

/// What runs on a convolution's input while it is copied into the padded buffer.
#[derive(Clone, Copy)]
pub(crate) enum Pre<'n, 'a> {
    /// Nothing.
    Identity,
    /// ELU.
    Elu,
    /// `v * a + b`.
    Affine { a: f32, b: f32 },
    /// InstanceNorm++ then ELU.
    NormElu(&'n Norm<'a>),
}

/// The primitive steps of a forward pass on tensors of `Self::E` (module docs).
pub(crate) trait Engine {
    /// One stored value of a tensor.
    type E: Copy;
    /// The geometry of the padded copy [`Engine::pad_for`] made.
    type Layout: Copy;

    /// Copies `pre(x)` (`shape`) into the engine's padded buffer, laid out for `conv`.
    fn pad_for(
        &mut self,
        conv: &Conv<'_>,
        x: &[Self::E],
        shape: Shape,
        pre: Pre<'_, '_>,
    ) -> Result<Self::Layout, NnError>;

    /// The 5 x 5 max pool (stride 1, padding 2 as -inf) of `x` (`shape`) into the padded
    /// buffer, laid out for `conv`.
    fn max_pool_for(&mut self, conv: &Conv<'_>, x: &[Self::E], shape: Shape) -> Result<Self::Layout, NnError>;

    /// Runs `conv` on the padded buffer (`layout`), then `pool`, stored into `out` by `store`.
    fn conv(
        &mut self,
        conv: &Conv<'_>,
        layout: Self::Layout,
        pool: Pool,
        store: Store,
        out: &mut [Self::E],
    ) -> Result<(), NnError>;

    /// `x = elu(x)`.
    fn elu_in_place(&mut self, x: &mut [Self::E]);

    /// `x += t` (equal lengths).
    fn add_assign(&mut self, x: &mut [Self::E], t: &[Self::E]);

    /// `dst += upsample_bilinear(src)` from `shape` to `[shape.c, h_out, w_out]`
    /// (`align_corners = true`).
    fn upsample_add(
        &mut self,
        src: &[Self::E],
        shape: Shape,
        h_out: usize,
        w_out: usize,
        dst: &mut [Self::E],
    ) -> Result<(), NnError>;

    /// `out /= sigma`.
    fn divide(&mut self, out: &mut [Self::E], sigma: f32);

    /// A residual block with the identity shortcut, in place on `x` (`shape`); `t` is a
    /// temporary of at least `x.len()` values.
    fn res_plain(
        &mut self,
        b: &ResBlock<'_>,
        x: &mut [Self::E],
        shape: Shape,
        t: &mut [Self::E],
    ) -> Result<(), NnError> {
        let t = prefix(t, x.len())?;
        let l = self.pad_for(&b.conv1, x, shape, Pre::NormElu(&b.norm1))?;
        self.conv(&b.conv1, l, Pool::None, Store::Write, t)?;
        let mid = Shape::new(b.conv1.c_out, shape.h, shape.w);
        let l = self.pad_for(&b.conv2, t, mid, Pre::NormElu(&b.norm2))?;
        // tch: x + h.
        self.conv(&b.conv2, l, Pool::None, Store::Add, x)
    }

    /// A 'down' block from `x` (`shape`, left intact) into `out`. conv1's output goes to
    /// `temp` when given (it is larger than `out` when pooling follows), else into `out`.
    fn res_down(
        &mut self,
        b: &ResBlock<'_>,
        x: &[Self::E],
        shape: Shape,
        out: &mut [Self::E],
        temp: Option<&mut [Self::E]>,
    ) -> Result<(), NnError> {
        let mid = Shape::new(b.conv1.c_out, shape.h, shape.w);
        let mid_len = mid.valid_len("residual block")?;
        let pool = if b.pool { Pool::Mean2x2 } else { Pool::None };
        let l = self.pad_for(&b.conv1, x, shape, Pre::NormElu(&b.norm1))?;
        let l2 = match temp {
            Some(t) => {
                let t = prefix(t, mid_len)?;
                self.conv(&b.conv1, l, Pool::None, Store::Write, t)?;
                self.pad_for(&b.conv2, t, mid, Pre::NormElu(&b.norm2))?
            }
            None => {
                self.conv(&b.conv1, l, Pool::None, Store::Write, out)?;
                self.pad_for(&b.conv2, out, mid, Pre::NormElu(&b.norm2))?
            }
        };
        self.conv(&b.conv2, l2, pool, Store::Write, out)?;
        let sc = b.shortcut.as_ref().ok_or(NnError::BadShape {
            what: "down block without shortcut",
        })?;
        // tch: shortcut(x) + h.
        let l = self.pad_for(sc, x, shape, Pre::Identity)?;
        self.conv(sc, l, pool, Store::Add, out)
    }

    /// The RCU, if there is one, in place on `x`; `t` is a temporary of `x.len()` values.
    fn rcu_opt(
        &mut self,
        rcu: &Option<Rcu<'_>>,
        x: &mut [Self::E],
        shape: Shape,
        t: &mut [Self::E],
    ) -> Result<(), NnError> {
        match rcu {
            Some(r) => self.rcu(r, x, shape, t),
            None => Ok(()),
        }
    }

    /// `x = x + conv2(elu(conv1(elu(x))))` per unit, in place.
    fn rcu(&mut self, rcu: &Rcu<'_>, x: &mut [Self::E], shape: Shape, t: &mut [Self::E]) -> Result<(), NnError> {
        let t = prefix(t, x.len())?;
        for [c1, c2] in rcu.blocks.iter().flatten() {
            let l = self.pad_for(c1, x, shape, Pre::Elu)?;
            self.conv(c1, l, Pool::None, Store::Write, t)?;
            let l = self.pad_for(c2, t, shape, Pre::Elu)?;
            self.conv(c2, l, Pool::None, Store::Add, x)?;
        }
        Ok(())
    }

    /// CRP then the output RCU of a RefineBlock, in place on `x`.
    ///
    /// CRP (tch): `x = elu(x); path = x; twice { path = conv(maxpool(path)); x = path + x }`.
    fn crp_and_output(
        &mut self,
        rf: &Refine<'_>,
        x: &mut [Self::E],
        shape: Shape,
        t: &mut [Self::E],
    ) -> Result<(), NnError> {
        let t = prefix(t, x.len())?;
        self.elu_in_place(x);
        let [c0, c1] = &rf.crp;
        let l = self.max_pool_for(c0, x, shape)?;
        self.conv(c0, l, Pool::None, Store::Write, t)?;
        self.add_assign(x, t);
        let l = self.max_pool_for(c1, t, shape)?;
        self.conv(c1, l, Pool::None, Store::Add, x)?;
        self.rcu(&rf.output, x, shape, t)
    }
}

/// The first `len` values of `t`, or [`NnError::ScratchTooSmall`].
fn prefix<E>(t: &mut [E], len: usize) -> Result<&mut [E], NnError> {
    let got = t.len();
    t.get_mut(..len).ok_or(NnError::ScratchTooSmall { needed: len, got })
}
