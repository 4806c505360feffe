//! The NCSNv2 tensor layout: which variables the network has, their shapes for a given `ngf`,
//! and the fixed order in which a weight file stores them.
//!
//! The order is the PyTorch `state_dict` names sorted bytewise (`begin_conv.bias`,
//! `begin_conv.weight`, `end_conv.bias`, ..., `res4.1.normalize2.gamma`), so a file needs no
//! names: table entry `i` is [`LAYOUT`]`[i]`, and a name is found by binary search.
//!
//! The table is generated at compile time by walking the architecture's tables
//! ([`crate::arch`]: `begin_conv`, `res1`..`res4`, `refine1`..`refine4`, `normalizer`,
//! `end_conv`, with the reference's residual, RCU, MSF and CRP blocks), then sorted. Shapes are
//! kept in units of the filter count `f = ngf` ([`Dim`]), so one table serves every `ngf`.
//!
//! For `f` filters the network has `1811 f^2 + 141 f + 1` parameters ([`param_count`]).

/// The number of variables NCSNv2 has (independent of `ngf`).
pub const TENSOR_COUNT: usize = 153;

pub use crate::arch::MAX_NAME_LEN;

/// The most dimensions a variable has (convolution weights: `[out, in, k, k]`).
pub const MAX_RANK: usize = 4;

pub use crate::arch::Dim;
use crate::arch::{
    ADAPT_RCU_UNITS, BEGIN_CONV, BLOCKS_PER_STAGE, CRP_STAGES, END_CONV, F1, IMAGE, NORMALIZER, RCU_CONVS,
    REFINE_STAGES, RES_STAGES, ResBlock, TensorName as Name,
};

/// The dimensions of a tensor, outermost first (`[out, in, k, k]` for a convolution weight,
/// `[c]` for a bias or a normalisation parameter).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Shape {
    dims: [u32; MAX_RANK],
    rank: u8,
}

impl Shape {
    /// A shape from `dims`, or `None` when there are more than [`MAX_RANK`] of them.
    pub fn new(dims: &[u32]) -> Option<Self> {
        if dims.len() > MAX_RANK {
            return None;
        }
        let mut d = [0u32; MAX_RANK];
        d[..dims.len()].copy_from_slice(dims);
        Some(Shape {
            dims: d,
            rank: dims.len() as u8,
        })
    }

    /// The dimensions, outermost first (`rank()` of them).
    pub fn dims(&self) -> &[u32] {
        &self.dims[..usize::from(self.rank).min(MAX_RANK)]
    }

    /// The number of dimensions.
    pub fn rank(&self) -> usize {
        usize::from(self.rank)
    }

    /// The number of elements (the product of the dimensions; 1 for rank 0), or `None` on
    /// overflow of a `u64`.
    pub fn numel(&self) -> Option<u64> {
        self.dims()
            .iter()
            .try_fold(1u64, |acc, &d| acc.checked_mul(u64::from(d)))
    }
}

/// One variable of the layout: its `state_dict` name and its shape in units of `ngf`.
#[derive(Clone, Copy, Debug)]
pub struct LayoutEntry {
    name: Name,
    rank: u8,
    dims: [Dim; MAX_RANK],
}

impl LayoutEntry {
    /// The PyTorch `state_dict` name, for example `res1.0.normalize1.alpha`.
    pub fn name(&self) -> &str {
        // The names are built from ASCII literals at compile time (checked by `build`), so
        // this never takes the fallback.
        core::str::from_utf8(self.name_bytes()).unwrap_or("")
    }

    /// The name as bytes (ASCII).
    pub fn name_bytes(&self) -> &[u8] {
        self.name.as_bytes()
    }

    /// The dimensions in units of `ngf`.
    pub fn dims(&self) -> &[Dim] {
        &self.dims[..usize::from(self.rank).min(MAX_RANK)]
    }

    /// The shape for `ngf` filters, or `None` when a dimension does not fit a `u32`.
    pub fn shape(&self, ngf: u32) -> Option<Shape> {
        let mut dims = [0u32; MAX_RANK];
        for (out, d) in dims.iter_mut().zip(self.dims()) {
            *out = d.at(ngf)?;
        }
        Some(Shape { dims, rank: self.rank })
    }
}

/// The variables of NCSNv2 in file order (bytewise-sorted `state_dict` names).
pub static LAYOUT: [LayoutEntry; TENSOR_COUNT] = build();

/// The position of the variable called `name` in [`LAYOUT`] (and so in a weight file's tensor
/// table), or `None` when NCSNv2 has no such variable. A binary search: the layout is sorted.
pub fn index_of(name: &str) -> Option<usize> {
    LAYOUT.binary_search_by(|e| e.name_bytes().cmp(name.as_bytes())).ok()
}

/// The number of parameters of NCSNv2 with `ngf` filters (`1811 f^2 + 141 f + 1`), or `None`
/// on overflow of a `u64`.
pub fn param_count(ngf: u32) -> Option<u64> {
    LAYOUT
        .iter()
        .try_fold(0u64, |acc, e| acc.checked_add(e.shape(ngf)?.numel()?))
}

// ---------------------------------------------------------------------------------------------
// Compile-time construction. Everything below runs in const evaluation; an `assert!` here is a
// build error, never a run-time panic.

/// The layout being assembled, in architecture order.
struct Builder {
    entries: [LayoutEntry; TENSOR_COUNT],
    len: usize,
}

const K3: Dim = Dim::Fixed(3);
/// Filler for unused trailing dimensions.
const NONE: Dim = Dim::Fixed(0);

impl Builder {
    const fn var(&mut self, name: Name, dims: &[Dim]) {
        assert!(
            name.is_valid(),
            "layout: a name longer than MAX_NAME_LEN or not printable ASCII"
        );
        assert!(self.len < TENSOR_COUNT, "layout: more variables than TENSOR_COUNT");
        assert!(dims.len() <= MAX_RANK);
        let mut d = [NONE; MAX_RANK];
        let mut i = 0;
        while i < dims.len() {
            d[i] = dims[i];
            i += 1;
        }
        self.entries[self.len] = LayoutEntry {
            name,
            rank: dims.len() as u8,
            dims: d,
        };
        self.len += 1;
    }

    /// `nn.Conv2d(c_in, c_out, k)`: `weight [c_out, c_in, k, k]`, `bias [c_out]` if it has one.
    const fn conv(&mut self, p: Name, c_in: Dim, c_out: Dim, k: Dim, bias: bool) {
        if bias {
            self.var(p.seg(b"bias"), &[c_out]);
        }
        self.var(p.seg(b"weight"), &[c_out, c_in, k, k]);
    }

    /// InstanceNorm++ over `c` channels: `alpha`, `beta`, `gamma`, each `[c]`.
    const fn norm(&mut self, p: Name, c: Dim) {
        self.var(p.seg(b"alpha"), &[c]);
        self.var(p.seg(b"beta"), &[c]);
        self.var(p.seg(b"gamma"), &[c]);
    }

    /// The reference's `ResidualBlock(c_in, c_out, resample, dilation)` ([`ResBlock`]):
    /// undilated 'down' blocks use `ConvMeanPool`, whose convolution sits one level deeper
    /// (`conv2.conv.*`, `shortcut.conv.*`).
    const fn residual(&mut self, p: Name, b: ResBlock) {
        self.norm(p.seg(b"normalize1"), b.c_in);
        let mid = b.mid();
        self.conv(p.seg(b"conv1"), b.c_in, mid, K3, true);
        self.norm(p.seg(b"normalize2"), mid);
        let conv2 = if b.pooled() {
            p.seg(b"conv2").seg(b"conv")
        } else {
            p.seg(b"conv2")
        };
        self.conv(conv2, mid, b.c_out, K3, true);
        match b.shortcut_kernel() {
            None => {}
            Some(k) => {
                let name = if b.pooled() {
                    p.seg(b"shortcut").seg(b"conv")
                } else {
                    p.seg(b"shortcut")
                };
                self.conv(name, b.c_in, b.c_out, Dim::Fixed(k), true);
            }
        }
    }

    /// `RCUBlock(features, n_blocks, n_stages)`: convolutions `{i+1}_{j+1}_conv` without bias.
    const fn rcu(&mut self, p: Name, features: Dim, n_blocks: u8, n_stages: u8) {
        let mut i = 0;
        while i < n_blocks {
            let mut j = 0;
            while j < n_stages {
                assert!(i < 9 && j < 9);
                let leaf = [b'1' + i, b'_', b'1' + j];
                self.conv(p.seg(&leaf).raw(b"_conv"), features, features, K3, false);
                j += 1;
            }
            i += 1;
        }
    }

    /// `RefineBlock(in_planes, features, start, end)`: an RCU per input, an MSF (one 3 x 3
    /// convolution with bias per input) unless `start`, a CRP, and the output RCU.
    const fn refine(&mut self, p: Name, in_planes: &[Dim], features: Dim, start: bool, output_units: u8) {
        let mut i = 0;
        while i < in_planes.len() {
            self.rcu(p.seg(b"adapt_convs").idx(i), in_planes[i], ADAPT_RCU_UNITS, RCU_CONVS);
            i += 1;
        }
        if !start {
            let mut i = 0;
            while i < in_planes.len() {
                self.conv(p.seg(b"msf").seg(b"convs").idx(i), in_planes[i], features, K3, true);
                i += 1;
            }
        }
        let mut s = 0;
        while s < CRP_STAGES as usize {
            self.conv(p.seg(b"crp").seg(b"convs").idx(s), features, features, K3, false);
            s += 1;
        }
        self.rcu(p.seg(b"output_convs"), features, output_units, RCU_CONVS);
    }
}

/// Walks NCSNv2 ([`crate::arch`]) and sorts the variables by name.
const fn build() -> [LayoutEntry; TENSOR_COUNT] {
    let placeholder = LayoutEntry {
        name: Name::ROOT,
        rank: 0,
        dims: [NONE; MAX_RANK],
    };
    let mut b = Builder {
        entries: [placeholder; TENSOR_COUNT],
        len: 0,
    };
    let root = Name::ROOT;

    b.conv(root.seg(BEGIN_CONV.as_bytes()), IMAGE, F1, K3, true);
    let mut s = 0;
    while s < RES_STAGES.len() {
        let stage = &RES_STAGES[s];
        let mut i = 0;
        while i < BLOCKS_PER_STAGE {
            b.residual(root.seg(stage.name.as_bytes()).idx(i), stage.block(i));
            i += 1;
        }
        s += 1;
    }
    let mut r = 0;
    while r < REFINE_STAGES.len() {
        let stage = &REFINE_STAGES[r];
        b.refine(
            root.seg(stage.name.as_bytes()),
            stage.in_planes,
            stage.features,
            stage.start(),
            stage.output_rcu_units,
        );
        r += 1;
    }
    b.norm(root.seg(NORMALIZER.as_bytes()), F1);
    b.conv(root.seg(END_CONV.as_bytes()), F1, IMAGE, K3, true);
    assert!(b.len == TENSOR_COUNT, "layout: fewer variables than TENSOR_COUNT");

    // Insertion sort by name (153 entries, compile time only).
    let mut e = b.entries;
    let mut i = 1;
    while i < TENSOR_COUNT {
        let mut j = i;
        while j > 0 && e[j].name.less(&e[j - 1].name) {
            let t = e[j];
            e[j] = e[j - 1];
            e[j - 1] = t;
            j -= 1;
        }
        i += 1;
    }
    // Strictly increasing: names are unique, so `index_of` is well defined.
    let mut i = 1;
    while i < TENSOR_COUNT {
        assert!(e[i - 1].name.less(&e[i].name), "layout: duplicate variable name");
        i += 1;
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fmt::Write;

    /// The reference list: `name [d0, d1, ...] F32` per line, dumped from the tch model for
    /// ngf 8 (the host's `sorted_variables`).
    const NGF8: &str = include_str!("testdata/ngf8_tensors.txt");

    fn render(ngf: u32) -> String {
        let mut out = String::new();
        for e in LAYOUT.iter() {
            let shape = e.shape(ngf).unwrap();
            let dims: Vec<String> = shape.dims().iter().map(|d| d.to_string()).collect();
            writeln!(out, "{} [{}] F32", e.name(), dims.join(", ")).unwrap();
        }
        out
    }

    #[test]
    fn ngf8_matches_the_tch_model() {
        assert_eq!(render(8).trim_end(), NGF8.trim_end());
    }

    #[test]
    fn parameter_count_formula() {
        for f in [1u32, 8, 16, 32] {
            let f64_ = u64::from(f);
            assert_eq!(param_count(f), Some(1811 * f64_ * f64_ + 141 * f64_ + 1), "ngf {f}");
        }
        assert_eq!(param_count(8), Some(117_033));
    }

    #[test]
    fn names_sorted_unique_and_found() {
        for (i, e) in LAYOUT.iter().enumerate() {
            assert!(e.name().len() <= MAX_NAME_LEN && !e.name().is_empty());
            assert_eq!(index_of(e.name()), Some(i));
            if i > 0 {
                assert!(LAYOUT[i - 1].name() < e.name());
            }
        }
        assert_eq!(index_of("res1.0.conv1.weigh"), None);
        assert_eq!(index_of(""), None);
        assert_eq!(index_of("zzz"), None);
        let longest = LAYOUT.iter().map(|e| e.name().len()).max().unwrap();
        assert_eq!(longest, 37);
    }

    #[test]
    fn shape_overflow_is_none() {
        let conv = &LAYOUT[index_of("res2.1.conv1.weight").unwrap()];
        assert_eq!(conv.shape(u32::MAX), None);
        assert_eq!(param_count(u32::MAX), None);
        let s = conv.shape(3).unwrap();
        assert_eq!(s.dims(), &[6, 6, 3, 3]);
        assert_eq!(s.numel(), Some(324));
        assert_eq!(Shape::new(&[1, 2, 3, 4, 5]), None);
    }
}
