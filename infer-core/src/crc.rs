//! CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320) over byte slices: the checksum
//! that closes every model blob. Byte-at-a-time with a 1 KiB table built at compile time.

/// CRC-32/ISO-HDLC of `bytes` (the zlib / PNG / Ethernet CRC).
pub const fn crc32(bytes: &[u8]) -> u32 {
    crc32_update(0xFFFF_FFFF, bytes) ^ 0xFFFF_FFFF
}

/// Feeds `bytes` into a running (pre-inverted) CRC state; start from `0xFFFF_FFFF` and
/// invert the final state, as [`crc32`] does.
pub const fn crc32_update(mut state: u32, bytes: &[u8]) -> u32 {
    let mut i = 0;
    while i < bytes.len() {
        state = TABLE[((state ^ bytes[i] as u32) & 0xFF) as usize] ^ (state >> 8);
        i += 1;
    }
    state
}

/// CRC of every byte value, one bit at a time (the table the byte loop reads).
const TABLE: [u32; 256] = {
    let mut table = [0u32; 256];
    let mut n = 0;
    while n < 256 {
        let mut c = n as u32;
        let mut bit = 0;
        while bit < 8 {
            let mask = (c & 1).wrapping_neg();
            c = (c >> 1) ^ (0xEDB8_8320 & mask);
            bit += 1;
        }
        table[n] = c;
        n += 1;
    }
    table
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value_of_the_standard() {
        // The catalogue check value of CRC-32/ISO-HDLC: crc32(b"123456789") = 0xCBF43926.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
    }

    #[test]
    fn incremental_equals_one_shot() {
        let data = b"spiking diffusion policy";
        let (a, b) = data.split_at(7);
        let state = crc32_update(crc32_update(0xFFFF_FFFF, a), b);
        assert_eq!(state ^ 0xFFFF_FFFF, crc32(data));
    }
}
