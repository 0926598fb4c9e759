//! Column blocks: a run of one channel's values, kept compactly and exactly.
//! Each value is taken as its bit pattern of `width` bytes, differenced from the
//! one before (wrapping), zigzag-coded so small steps either way are small
//! numbers, split into byte planes (every value's low byte, then every next
//! byte...), and the planes compressed with zstd. Neighbouring samples share
//! their sign, exponent and high mantissa, so the high planes are nearly all
//! zero; noise stays only in the low ones. Decoding gives the bits back.

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum BlockError {
    #[error("block does not decompress: {0}")]
    Corrupt(String),
    #[error("block holds {found} bytes, {expected} expected")]
    Length { found: usize, expected: usize },
}

/// zstd level: the writer compresses every throw of every switch; level 3 keeps
/// that a few ms per throw (level 9 was about 5 % smaller at 4x the time).
const LEVEL: i32 = 3;

fn mask(width: usize) -> u64 {
    if width >= 8 {
        u64::MAX
    } else {
        (1u64 << (8 * width)) - 1
    }
}

/// Encode `values`, each a bit pattern of `width` bytes (1 to 8) in its low bytes.
pub fn encode(values: &[u64], width: usize) -> Vec<u8> {
    let (m, bits) = (mask(width), 8 * width as u32);
    let mut planes = vec![0u8; values.len() * width];
    let mut prev = 0u64;
    for (i, &v) in values.iter().enumerate() {
        let d = v.wrapping_sub(prev) & m;
        prev = v;
        // Sign-extend the width-wide difference, then zigzag it.
        let signed = ((d << (64 - bits)) as i64) >> (64 - bits);
        let z = ((signed << 1) ^ (signed >> 63)) as u64 & m;
        for k in 0..width {
            planes[k * values.len() + i] = (z >> (8 * k)) as u8;
        }
    }
    compress(&planes)
}

thread_local! {
    /// One compression context per thread, reused: a fresh one per block
    /// allocated its tables each time (a few hundred kB, above the C allocator's
    /// mmap threshold, so mapped, zeroed by the kernel and unmapped again for each
    /// of a throw's 45 blocks).
    static COMPRESSOR: std::cell::RefCell<Option<zstd::bulk::Compressor<'static>>> =
        const { std::cell::RefCell::new(None) };
}

fn compress(data: &[u8]) -> Vec<u8> {
    // Compressing a memory buffer only fails on allocation.
    COMPRESSOR.with_borrow_mut(|c| {
        let c = c.get_or_insert_with(|| zstd::bulk::Compressor::new(LEVEL).expect("zstd context"));
        c.compress(data).expect("zstd compresses in memory")
    })
}

/// Decode `n` values of `width` bytes.
pub fn decode(data: &[u8], width: usize, n: usize) -> Result<Vec<u64>, BlockError> {
    let expected = n * width;
    let planes = zstd::bulk::decompress(data, expected).map_err(|e| BlockError::Corrupt(e.to_string()))?;
    if planes.len() != expected {
        return Err(BlockError::Length {
            found: planes.len(),
            expected,
        });
    }
    let m = mask(width);
    let mut out = Vec::with_capacity(n);
    let mut prev = 0u64;
    for i in 0..n {
        let mut z = 0u64;
        for k in 0..width {
            z |= u64::from(planes[k * n + i]) << (8 * k);
        }
        let d = ((z >> 1) ^ (z & 1).wrapping_neg()) & m;
        prev = prev.wrapping_add(d) & m;
        out.push(prev);
    }
    Ok(out)
}

/// `f64`s exactly (NaN kept as the canonical NaN).
pub fn encode_f64(values: &[f64]) -> Vec<u8> {
    encode(&values.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), 8)
}

pub fn decode_f64(data: &[u8], n: usize) -> Result<Vec<f64>, BlockError> {
    Ok(decode(data, 8, n)?.into_iter().map(f64::from_bits).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn every_width_round_trips_exactly(values in proptest::collection::vec(any::<u64>(), 0..300), width in 1usize..=8) {
            let v: Vec<u64> = values.iter().map(|x| x & mask(width)).collect();
            prop_assert_eq!(decode(&encode(&v, width), width, v.len()).expect("decodes"), v);
        }

        #[test]
        fn floats_round_trip_bit_for_bit(values in proptest::collection::vec(any::<f64>(), 0..300)) {
            let back = decode_f64(&encode_f64(&values), values.len()).expect("decodes");
            prop_assert!(back.iter().zip(&values).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }

    #[test]
    fn a_smooth_curve_compresses_and_a_wrong_length_is_refused() {
        let curve: Vec<u64> = (0..3000)
            .map(|i| u64::from(((i as f32 * 0.002).sin() * 30.0).to_bits()))
            .collect();
        let data = encode(&curve, 4);
        assert!(
            data.len() < curve.len() * 4 / 2,
            "{} bytes for {} f32",
            data.len(),
            curve.len()
        );
        assert!(decode(&data, 4, curve.len() + 1).is_err());
        assert!(decode(b"not zstd", 4, 3).is_err());
    }
}
