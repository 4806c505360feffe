//! The NCSNv2 tensor layout: which variables the network has, their shapes for a given `ngf`,
//! and the fixed order in which a weight file stores them.
//!
//! The order is the PyTorch `state_dict` names sorted bytewise (`begin_conv.bias`,
//! `begin_conv.weight`, `end_conv.bias`, ..., `res4.1.normalize2.gamma`), so a file needs no
//! names: table entry `i` is [`LAYOUT`]`[i]`, and a name is found by binary search.
//!
//! The table is generated at compile time by walking the architecture the same way the host's
//! `Ncsnv2::new` builds it (`begin_conv`, `res1`..`res4`, `refine1`..`refine4`, `normalizer`,
//! `end_conv`, with the reference's residual, RCU, MSF and CRP blocks), then sorted. Shapes are
//! kept in units of the filter count `f = ngf` ([`Dim`]), so one table serves every `ngf`.
//!
//! For `f` filters the network has `1811 f^2 + 141 f + 1` parameters ([`param_count`]).

/// The number of variables NCSNv2 has (independent of `ngf`).
pub const TENSOR_COUNT: usize = 153;

/// The longest variable name, in bytes (`refine2.adapt_convs.1.1_1_conv.weight` is 37).
pub const MAX_NAME_LEN: usize = 40;

/// The most dimensions a variable has (convolution weights: `[out, in, k, k]`).
pub const MAX_RANK: usize = 4;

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
}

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
        let len = self.name.len.min(MAX_NAME_LEN);
        &self.name.bytes[..len]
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

/// A name being assembled from `.`-separated segments.
#[derive(Clone, Copy, Debug)]
struct Name {
    bytes: [u8; MAX_NAME_LEN],
    len: usize,
}

impl Name {
    const EMPTY: Name = Name {
        bytes: [0; MAX_NAME_LEN],
        len: 0,
    };

    /// Appends bytes without a separator.
    const fn raw(mut self, s: &[u8]) -> Name {
        let mut i = 0;
        while i < s.len() {
            assert!(self.len < MAX_NAME_LEN, "layout: name longer than MAX_NAME_LEN");
            assert!(s[i].is_ascii_graphic(), "layout: names are printable ASCII");
            self.bytes[self.len] = s[i];
            self.len += 1;
            i += 1;
        }
        self
    }

    /// Appends `.segment` (or just `segment` at the start).
    const fn seg(self, s: &[u8]) -> Name {
        let this = if self.len > 0 { self.raw(b".") } else { self };
        this.raw(s)
    }

    /// Appends `.i` for a module index `i < 10`.
    const fn idx(self, i: usize) -> Name {
        assert!(i < 10, "layout: module indices are single digits");
        self.seg(&[b'0' + i as u8])
    }

    /// Byte-wise comparison (`<`), the order of a Rust `str` and of Python's sorted().
    const fn less(&self, other: &Name) -> bool {
        let mut i = 0;
        while i < self.len && i < other.len {
            if self.bytes[i] != other.bytes[i] {
                return self.bytes[i] < other.bytes[i];
            }
            i += 1;
        }
        self.len < other.len
    }
}

/// The layout being assembled, in architecture order.
struct Builder {
    entries: [LayoutEntry; TENSOR_COUNT],
    len: usize,
}

const F1: Dim = Dim::Ngf(1);
const F2: Dim = Dim::Ngf(2);
/// The one image channel (`CHANNELS` in the host model).
const IMAGE: Dim = Dim::Fixed(1);
const K3: Dim = Dim::Fixed(3);
const K1: Dim = Dim::Fixed(1);
/// Filler for unused trailing dimensions.
const NONE: Dim = Dim::Fixed(0);

impl Builder {
    const fn var(&mut self, name: Name, dims: &[Dim]) {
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

    /// The reference's `ResidualBlock(c_in, c_out, resample, dilation)` (host
    /// `layers::ResidualBlock::new`): undilated 'down' blocks use `ConvMeanPool`, whose
    /// convolution sits one level deeper (`conv2.conv.*`, `shortcut.conv.*`).
    const fn residual(&mut self, p: Name, c_in: Dim, c_out: Dim, down: bool, dilated: bool) {
        self.norm(p.seg(b"normalize1"), c_in);
        let mid = if down { c_in } else { c_out };
        self.conv(p.seg(b"conv1"), c_in, mid, K3, true);
        self.norm(p.seg(b"normalize2"), mid);
        let pooled = down && !dilated;
        let conv2 = if pooled {
            p.seg(b"conv2").seg(b"conv")
        } else {
            p.seg(b"conv2")
        };
        self.conv(conv2, mid, c_out, K3, true);
        let c_differ = !matches!((c_in, c_out), (Dim::Ngf(a), Dim::Ngf(b)) if a == b);
        if down || c_differ {
            if pooled {
                self.conv(p.seg(b"shortcut").seg(b"conv"), c_in, c_out, K1, true);
            } else if dilated {
                self.conv(p.seg(b"shortcut"), c_in, c_out, K3, true);
            } else {
                self.conv(p.seg(b"shortcut"), c_in, c_out, K1, true);
            }
        }
    }

    /// `RCUBlock(features, n_blocks, n_stages)`: convolutions `{i+1}_{j+1}_conv` without bias.
    const fn rcu(&mut self, p: Name, features: Dim, n_blocks: usize, n_stages: usize) {
        let mut i = 0;
        while i < n_blocks {
            let mut j = 0;
            while j < n_stages {
                assert!(i < 9 && j < 9);
                let leaf = [b'1' + i as u8, b'_', b'1' + j as u8];
                self.conv(p.seg(&leaf).raw(b"_conv"), features, features, K3, false);
                j += 1;
            }
            i += 1;
        }
    }

    /// `RefineBlock(in_planes, features, start, end)`: an RCU (2 blocks x 2 stages) per input,
    /// an MSF (one 3 x 3 convolution with bias per input) unless `start`, a 2-stage CRP, and
    /// an output RCU of 3 blocks at the `end`, else 1.
    const fn refine(&mut self, p: Name, in_planes: &[Dim], features: Dim, start: bool, end: bool) {
        let mut i = 0;
        while i < in_planes.len() {
            self.rcu(p.seg(b"adapt_convs").idx(i), in_planes[i], 2, 2);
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
        while s < 2 {
            self.conv(p.seg(b"crp").seg(b"convs").idx(s), features, features, K3, false);
            s += 1;
        }
        self.rcu(p.seg(b"output_convs"), features, if end { 3 } else { 1 }, 2);
    }
}

/// Walks NCSNv2 (host `Ncsnv2::new`) and sorts the variables by name.
const fn build() -> [LayoutEntry; TENSOR_COUNT] {
    let placeholder = LayoutEntry {
        name: Name::EMPTY,
        rank: 0,
        dims: [NONE; MAX_RANK],
    };
    let mut b = Builder {
        entries: [placeholder; TENSOR_COUNT],
        len: 0,
    };
    let root = Name::EMPTY;

    b.conv(root.seg(b"begin_conv"), IMAGE, F1, K3, true);
    // (stage, in, out, 'down', dilated) for block 0; block 1 is out -> out, not down.
    let stages: [(&[u8], Dim, Dim, bool, bool); 4] = [
        (b"res1", F1, F1, false, false),
        (b"res2", F1, F2, true, false),
        (b"res3", F2, F2, true, true),
        (b"res4", F2, F2, true, true),
    ];
    let mut s = 0;
    while s < stages.len() {
        let (name, c_in, c_out, down, dilated) = stages[s];
        b.residual(root.seg(name).idx(0), c_in, c_out, down, dilated);
        b.residual(root.seg(name).idx(1), c_out, c_out, false, dilated);
        s += 1;
    }
    b.refine(root.seg(b"refine1"), &[F2], F2, true, false);
    b.refine(root.seg(b"refine2"), &[F2, F2], F2, false, false);
    b.refine(root.seg(b"refine3"), &[F2, F2], F1, false, false);
    b.refine(root.seg(b"refine4"), &[F1, F1], F1, false, true);
    b.norm(root.seg(b"normalizer"), F1);
    b.conv(root.seg(b"end_conv"), F1, IMAGE, K3, true);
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
