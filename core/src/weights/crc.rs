//! CRC-32 (IEEE 802.3, the zlib / PNG / gzip `crc32`): reflected, polynomial 0xEDB88320,
//! initial value and final xor 0xFFFFFFFF.
//!
//! A byte-at-a-time table, built at compile time (1 KiB of flash). A weight file is checked
//! once at load, so the simple loop is enough; slicing-by-8 would trade 7 KiB for speed.

/// The reflected IEEE polynomial.
const POLY: u32 = 0xEDB8_8320;

/// `TABLE[b]`: the CRC register after shifting the byte `b` through it.
static TABLE: [u32; 256] = table();

const fn table() -> [u32; 256] {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 { (c >> 1) ^ POLY } else { c >> 1 };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
}

/// A running CRC-32, for data that arrives in pieces.
#[derive(Clone, Copy, Debug)]
pub struct Crc32 {
    /// The register, pre-inverted (the final xor is applied by [`Crc32::finish`]).
    state: u32,
}

impl Default for Crc32 {
    fn default() -> Self {
        Self::new()
    }
}

impl Crc32 {
    /// A CRC of nothing so far.
    pub const fn new() -> Self {
        Crc32 { state: 0xFFFF_FFFF }
    }

    /// Feeds `data`.
    pub fn update(&mut self, data: &[u8]) {
        let mut c = self.state;
        for &b in data {
            c = TABLE[usize::from((c as u8) ^ b)] ^ (c >> 8);
        }
        self.state = c;
    }

    /// The CRC of everything fed so far.
    pub const fn finish(&self) -> u32 {
        self.state ^ 0xFFFF_FFFF
    }
}

/// The CRC-32 of `data` (equal to Python's `zlib.crc32(data)`).
pub fn crc32(data: &[u8]) -> u32 {
    let mut c = Crc32::new();
    c.update(data);
    c.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit-by-bit reference, straight from the definition.
    fn slow(data: &[u8]) -> u32 {
        let mut c = 0xFFFF_FFFFu32;
        for &b in data {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 != 0 { (c >> 1) ^ POLY } else { c >> 1 };
            }
        }
        !c
    }

    #[test]
    fn known_vectors() {
        // The CRC catalogue's check value for CRC-32/ISO-HDLC.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
        // zlib.crc32(b"a") and zlib.crc32(b"The quick brown fox jumps over the lazy dog").
        assert_eq!(crc32(b"a"), 0xE8B7_BE43);
        assert_eq!(crc32(b"The quick brown fox jumps over the lazy dog"), 0x414F_A339);
        assert_eq!(TABLE[1], 0x7707_3096);
    }

    #[test]
    fn pieces_and_reference_agree() {
        let data: Vec<u8> = (0..1000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        let whole = crc32(&data);
        assert_eq!(whole, slow(&data));
        let mut c = Crc32::new();
        for piece in data.chunks(37) {
            c.update(piece);
        }
        assert_eq!(c.finish(), whole);
    }

    #[test]
    fn crc_of_message_and_its_crc_is_the_residue() {
        // Appending the CRC little-endian gives the fixed residue 0x2144DF1C: why a trailing
        // CRC catches every single-bit error, including in the CRC itself.
        let mut data = b"weights".to_vec();
        let c = crc32(&data);
        data.extend_from_slice(&c.to_le_bytes());
        assert_eq!(crc32(&data), 0x2144_DF1C);
    }
}
