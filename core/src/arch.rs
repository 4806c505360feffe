//! The NCSNv2 architecture, described once (ermongroup/ncsnv2 `models/ncsnv2.py`, class
//! `NCSNv2`, the branch for images other than 28 x 28): the stages, their channels in units
//! of the filter count `f = ngf`, their resampling and dilation.
//!
//! Everything that has the network's shape is derived from these tables: the weight file's
//! tensor list ([`crate::weights::layout`]), the no_std network's tensor resolution
//! ([`crate::nn::ncsnv2`]), and outside this crate the ONNX graph (`traj-export`) and the
//! libtorch training model (`traj-host`).
//!
//! ```text
//!   x [1, 6, n] -> 2x - 1 -> begin_conv (3 x 3, 1 -> f)
//!     -> res1 -> res2 -> res3 -> res4              (RES_STAGES, 2 residual blocks each)
//!     -> refine1([res4]) -> refine2([res3, ref1])  (REFINE_STAGES: the skip, then the
//!     -> refine3([res2, ref2]) -> refine4([res1, ref3])   previous refine output)
//!     -> normalizer (IN++) -> ELU -> end_conv (3 x 3, f -> 1) -> / sigma
//! ```
//!
//! A residual block is `IN++ -> ELU -> conv1 -> IN++ -> ELU -> conv2`, plus a shortcut
//! ([`ResBlock`] says which convolutions it has). A refine block is an RCU of
//! [`ADAPT_RCU_UNITS`] units per input, a multi-scale fusion (one 3 x 3 convolution per input,
//! upsampling to the first input's size) unless it has one input, a chained residual pooling
//! of [`CRP_STAGES`] stages, and an output RCU ([`RefineStage`]). Every RCU unit is
//! [`RCU_CONVS`] bias-free 3 x 3 convolutions. Every InstanceNorm++ uses the variance floor
//! [`NORM_EPS`].
//!
//! Each consumer writes out the layers of these blocks in its own terms (const tensor names
//! here, resolved tensors in the no_std network, ONNX nodes, tch modules), but takes every
//! choice that varies between blocks from here: the channels, [`Resample`], the dilation, and
//! [`ResBlock`]'s rules for conv1's width, the mean pool and the shortcut.

/// Image rows: t, x, y, vx, vy and a zero row.
pub const ROWS: usize = 6;

/// Image channels of the network's input and output.
pub const IMAGE_CHANNELS: u8 = 1;

/// Residual blocks per stage of [`RES_STAGES`].
pub const BLOCKS_PER_STAGE: usize = 2;

/// RCU units of each input's adaptation in a refine block.
pub const ADAPT_RCU_UNITS: u8 = 2;

/// Convolutions per RCU unit (`{unit}_{1..}_conv`).
pub const RCU_CONVS: u8 = 2;

/// Convolutions of a chained residual pooling (`crp.convs.{0..}`), each after a 5 x 5 max pool.
pub const CRP_STAGES: u8 = 2;

/// The variance floor of InstanceNorm++, for the spatial variance of each channel and for the
/// variance of the channel means across channels (the reference's 1e-5 in both places).
///
/// An f64 because libtorch takes its `instance_norm` epsilon as one (the training model);
/// the no_std network and the ONNX graph use [`NORM_EPS_F32`], and the batched host engine,
/// which accumulates in f64, widens that f32 back (so that it adds the same epsilon as the
/// f32 kernels it is checked against).
pub const NORM_EPS: f64 = 1e-5;

/// [`NORM_EPS`] rounded to f32 (`1e-5_f32`, bits `0x3727_c5ac`), for the f32 computations.
pub const NORM_EPS_F32: f32 = NORM_EPS as f32;

// The f64 constant rounds to the f32 that the literal `1e-5_f32` is: both widths are the
// reference's 1e-5, and the f32 one is the constant the shipped ONNX graph holds.
const _: () = assert!(NORM_EPS_F32.to_bits() == 0x3727_c5ac);

/// One dimension of a variable, in units of the filter count `f = ngf`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Dim {
    /// A size that does not depend on `ngf` (a kernel size, the one image channel).
    Fixed(u8),
    /// `k * ngf` channels.
    Ngf(u8),
}

impl Dim {
    /// The size for `ngf` filters, or `None` when it does not fit a `u32`.
    pub const fn at(self, ngf: u32) -> Option<u32> {
        match self {
            Dim::Fixed(n) => Some(n as u32),
            Dim::Ngf(k) => (k as u32).checked_mul(ngf),
        }
    }

    /// The size for `ngf` filters as a `usize`, or `None` on overflow.
    pub const fn channels(self, ngf: usize) -> Option<usize> {
        match self {
            Dim::Fixed(n) => Some(n as usize),
            Dim::Ngf(k) => (k as usize).checked_mul(ngf),
        }
    }

    /// Whether two dimensions are the same size for every `ngf`.
    pub const fn same(self, other: Dim) -> bool {
        match (self, other) {
            (Dim::Fixed(a), Dim::Fixed(b)) | (Dim::Ngf(a), Dim::Ngf(b)) => a == b,
            _ => false,
        }
    }
}

/// `f` channels.
pub const F1: Dim = Dim::Ngf(1);
/// `2 f` channels.
pub const F2: Dim = Dim::Ngf(2);
/// The one image channel.
pub const IMAGE: Dim = Dim::Fixed(IMAGE_CHANNELS);

/// The reference's `resample` argument of a residual block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Resample {
    /// `resample=None`: the block keeps its input's resolution.
    None,
    /// `resample='down'`: conv1 keeps the input's channels; without dilation conv2 and the
    /// shortcut are `ConvMeanPool` and halve the resolution, with dilation they are dilated
    /// 3 x 3 convolutions and the resolution stays ([`ResBlock::pooled`]).
    Down,
}

/// A stage of [`BLOCKS_PER_STAGE`] residual blocks: the first maps `c_in` to `c_out` with the
/// stage's `resample`, the others keep `c_out` and the resolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ResStage {
    /// The `state_dict` prefix (`res1`).
    pub name: &'static str,
    /// Input channels.
    pub c_in: Dim,
    /// Output channels.
    pub c_out: Dim,
    /// The first block's `resample` (the other blocks have [`Resample::None`]).
    pub resample: Resample,
    /// The reference's `dilation` argument (`None`: plain convolutions).
    pub dilation: Option<u8>,
}

impl ResStage {
    /// Block `i` of the stage (`i < BLOCKS_PER_STAGE`).
    pub const fn block(&self, i: usize) -> ResBlock {
        if i == 0 {
            ResBlock {
                c_in: self.c_in,
                c_out: self.c_out,
                resample: self.resample,
                dilation: self.dilation,
            }
        } else {
            ResBlock {
                c_in: self.c_out,
                c_out: self.c_out,
                resample: Resample::None,
                dilation: self.dilation,
            }
        }
    }
}

/// One residual block (the reference's `ResidualBlock(c_in, c_out, resample, dilation)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ResBlock {
    /// Input channels.
    pub c_in: Dim,
    /// Output channels.
    pub c_out: Dim,
    /// The reference's `resample`.
    pub resample: Resample,
    /// The reference's `dilation`.
    pub dilation: Option<u8>,
}

impl ResBlock {
    /// Whether the block is `resample='down'`.
    pub const fn down(&self) -> bool {
        matches!(self.resample, Resample::Down)
    }

    /// The dilation of the 3 x 3 convolutions (1 when plain).
    pub const fn conv_dilation(&self) -> u8 {
        match self.dilation {
            Some(d) => d,
            None => 1,
        }
    }

    /// conv1's output channels: `c_in` for a 'down' block, else `c_out`.
    pub const fn mid(&self) -> Dim {
        if self.down() { self.c_in } else { self.c_out }
    }

    /// Whether conv2 and the shortcut are `ConvMeanPool` (a 'down' block without dilation):
    /// their convolutions sit one level deeper (`conv2.conv`, `shortcut.conv`) and a 2 x 2
    /// mean pool follows them.
    pub const fn pooled(&self) -> bool {
        self.down() && self.dilation.is_none()
    }

    /// The shortcut convolution's kernel size, or `None` for the identity (a block that keeps
    /// its resolution and channels): 1 x 1 when pooled or undilated, 3 x 3 for a dilated
    /// block. The shortcut has [`ResBlock::conv_dilation`] too (1 for every 1 x 1 one).
    pub const fn shortcut_kernel(&self) -> Option<u8> {
        if !self.down() && self.c_in.same(self.c_out) {
            None
        } else if self.pooled() || self.dilation.is_none() {
            Some(1)
        } else {
            Some(3)
        }
    }
}

/// The residual stages, in order; stage `i`'s output is `layer{i+1}`.
pub const RES_STAGES: [ResStage; 4] = [
    ResStage {
        name: "res1",
        c_in: F1,
        c_out: F1,
        resample: Resample::None,
        dilation: None,
    },
    ResStage {
        name: "res2",
        c_in: F1,
        c_out: F2,
        resample: Resample::Down,
        dilation: None,
    },
    ResStage {
        name: "res3",
        c_in: F2,
        c_out: F2,
        resample: Resample::Down,
        dilation: Some(2),
    },
    ResStage {
        name: "res4",
        c_in: F2,
        c_out: F2,
        resample: Resample::Down,
        dilation: Some(4),
    },
];

/// A RefineNet block (the reference's `RefineBlock(in_planes, features, start, end)`): its
/// inputs are the output of the residual stage `skip` and, unless it is the first, the
/// previous refine block's output; the result has the skip's resolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RefineStage {
    /// The `state_dict` prefix (`refine1`).
    pub name: &'static str,
    /// The index into [`RES_STAGES`] of the skip input.
    pub skip: usize,
    /// Channels of each input (one input: `start`, no fusion).
    pub in_planes: &'static [Dim],
    /// Output channels.
    pub features: Dim,
    /// Output RCU units (the reference: 3 at the `end`, else 1).
    pub output_rcu_units: u8,
}

impl RefineStage {
    /// The reference's `start`: one input, no multi-scale fusion.
    pub const fn start(&self) -> bool {
        self.in_planes.len() == 1
    }

    /// The reference's `end`: the last block, with 3 output RCU units.
    pub const fn end(&self) -> bool {
        self.output_rcu_units == 3
    }
}

/// The refine blocks, in order (the last one's output goes to `normalizer`).
pub const REFINE_STAGES: [RefineStage; 4] = [
    RefineStage {
        name: "refine1",
        skip: 3,
        in_planes: &[F2],
        features: F2,
        output_rcu_units: 1,
    },
    RefineStage {
        name: "refine2",
        skip: 2,
        in_planes: &[F2, F2],
        features: F2,
        output_rcu_units: 1,
    },
    RefineStage {
        name: "refine3",
        skip: 1,
        in_planes: &[F2, F2],
        features: F1,
        output_rcu_units: 1,
    },
    RefineStage {
        name: "refine4",
        skip: 0,
        in_planes: &[F1, F1],
        features: F1,
        output_rcu_units: 3,
    },
];

/// `begin_conv`: 3 x 3, [`IMAGE`] -> [`F1`], with bias.
pub const BEGIN_CONV: &str = "begin_conv";
/// `normalizer`: InstanceNorm++ over [`F1`] channels.
pub const NORMALIZER: &str = "normalizer";
/// `end_conv`: 3 x 3, [`F1`] -> [`IMAGE`], with bias.
pub const END_CONV: &str = "end_conv";

// The chain the tables describe: each refine block takes the stages from the last back, and
// the channels line up (a stage's input is the previous stage's output; a refine block's
// inputs are its skip's output and the previous block's features).
const _: () = {
    let mut i = 1;
    while i < RES_STAGES.len() {
        assert!(RES_STAGES[i].c_in.same(RES_STAGES[i - 1].c_out));
        i += 1;
    }
    assert!(RES_STAGES[0].c_in.same(F1));
    let mut r = 0;
    while r < REFINE_STAGES.len() {
        let s = &REFINE_STAGES[r];
        assert!(s.skip == RES_STAGES.len() - 1 - r);
        assert!(s.in_planes[0].same(RES_STAGES[s.skip].c_out));
        assert!(s.start() == (r == 0));
        if r > 0 {
            assert!(s.in_planes[1].same(REFINE_STAGES[r - 1].features));
        }
        assert!(s.end() == (r == REFINE_STAGES.len() - 1));
        r += 1;
    }
    assert!(REFINE_STAGES[REFINE_STAGES.len() - 1].features.same(F1));
};

/// The longest variable name, in bytes (`refine2.adapt_convs.1.1_1_conv.weight` is 37).
pub const MAX_NAME_LEN: usize = 40;

/// A `state_dict` name assembled from `.`-separated segments without allocating, alike in
/// const contexts (the weight layout's table) and at run time (the network's tensor lookup).
/// A name longer than [`MAX_NAME_LEN`] or with a byte that is not printable ASCII is marked
/// invalid instead of panicking; an invalid name names no tensor.
#[derive(Clone, Copy, Debug)]
pub struct TensorName {
    bytes: [u8; MAX_NAME_LEN],
    len: usize,
    valid: bool,
}

impl TensorName {
    /// The empty name, to which the first segment is appended.
    pub const ROOT: TensorName = TensorName {
        bytes: [0; MAX_NAME_LEN],
        len: 0,
        valid: true,
    };

    /// Appends bytes without a separator (`1_1` then `_conv`).
    pub const fn raw(mut self, s: &[u8]) -> TensorName {
        let mut i = 0;
        while i < s.len() {
            if self.len >= MAX_NAME_LEN || !s[i].is_ascii_graphic() {
                self.valid = false;
                return self;
            }
            self.bytes[self.len] = s[i];
            self.len += 1;
            i += 1;
        }
        self
    }

    /// Appends `.segment` (or `segment` alone at the root).
    pub const fn seg(self, segment: &[u8]) -> TensorName {
        let this = if self.len > 0 { self.raw(b".") } else { self };
        this.raw(segment)
    }

    /// Appends `.i` for a module index `i < 10` (larger indices make the name invalid).
    pub const fn idx(self, i: usize) -> TensorName {
        if i < 10 {
            self.seg(&[b'0' + i as u8])
        } else {
            TensorName { valid: false, ..self }
        }
    }

    /// Whether the name fits and is printable ASCII.
    pub const fn is_valid(&self) -> bool {
        self.valid
    }

    /// The name's bytes (empty for an invalid name).
    pub const fn as_bytes(&self) -> &[u8] {
        match self.bytes.split_at_checked(self.len) {
            Some((name, _)) if self.valid => name,
            _ => &[],
        }
    }

    /// The name as text (`None` for an invalid name).
    pub fn as_str(&self) -> Option<&str> {
        if !self.valid {
            return None;
        }
        core::str::from_utf8(self.as_bytes()).ok()
    }

    /// Byte-wise `self < other`, the order of a Rust `str` and of Python's `sorted()`.
    pub const fn less(&self, other: &TensorName) -> bool {
        let (a, b) = (self.as_bytes(), other.as_bytes());
        let mut i = 0;
        while i < a.len() && i < b.len() {
            if a[i] != b[i] {
                return a[i] < b[i];
            }
            i += 1;
        }
        a.len() < b.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_follow_the_reference() {
        let res2 = RES_STAGES[1].block(0);
        assert!(res2.down() && res2.pooled());
        assert_eq!(RES_STAGES[1].block(1).resample, Resample::None);
        assert_eq!(res2.shortcut_kernel(), Some(1));
        assert_eq!(res2.mid(), F1);
        let res3 = RES_STAGES[2].block(0);
        assert!(!res3.pooled());
        assert_eq!(res3.shortcut_kernel(), Some(3));
        assert_eq!(res3.conv_dilation(), 2);
        let plain = RES_STAGES[0].block(1);
        assert_eq!(plain.shortcut_kernel(), None);
        assert_eq!(plain.conv_dilation(), 1);
        assert_eq!(RES_STAGES[3].block(1).c_in, F2);
    }

    #[test]
    fn names_are_assembled_and_refused_without_panicking() {
        let name = TensorName::ROOT.seg(b"res1").idx(0).seg(b"conv1").seg(b"weight");
        assert_eq!(name.as_str(), Some("res1.0.conv1.weight"));
        let leaf = TensorName::ROOT.seg(b"rcu").seg(b"1_2").raw(b"_conv");
        assert_eq!(leaf.as_str(), Some("rcu.1_2_conv"));
        assert!(TensorName::ROOT.seg(b"a").less(&TensorName::ROOT.seg(b"a").seg(b"b")));
        assert!(!TensorName::ROOT.seg(b"b").less(&TensorName::ROOT.seg(b"a")));
        let long = TensorName::ROOT.seg(&[b'x'; MAX_NAME_LEN]).seg(b"y");
        assert!(!long.is_valid());
        assert_eq!(long.as_str(), None);
        assert!(!TensorName::ROOT.idx(10).is_valid());
        assert!(!TensorName::ROOT.seg(b"a b").is_valid());
        assert!(TensorName::ROOT.seg(&[b'x'; MAX_NAME_LEN]).is_valid());
    }
}
