//! CRC-16 of Dynamixel Protocol 2.0: CRC-16/BUYPASS (polynomial `0x8005`, initial value 0,
//! not reflected, no final XOR), as in the ROBOTIS e-manual's "CRC calculation" page.
//!
//! The CRC covers every byte from the header through the last parameter, after byte stuffing.

const POLYNOMIAL: u16 = 0x8005;

/// Byte-at-a-time lookup table, built at compile time.
const TABLE: [u16; 256] = build_table();

const fn build_table() -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut index = 0;
    while index < 256 {
        let mut crc = (index as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 { (crc << 1) ^ POLYNOMIAL } else { crc << 1 };
            bit += 1;
        }
        table[index] = crc;
        index += 1;
    }
    table
}

/// Continues a CRC over more bytes (a running CRC, as the Fast Sync Read reply needs).
#[must_use]
pub fn update(crc: u16, bytes: &[u8]) -> u16 {
    bytes.iter().fold(crc, |crc, &byte| {
        let index = usize::from((crc >> 8) as u8 ^ byte);
        (crc << 8) ^ TABLE[index]
    })
}

/// CRC of `bytes` from the initial value 0.
#[must_use]
pub fn checksum(bytes: &[u8]) -> u16 {
    update(0, bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit-by-bit reference implementation, to check the table.
    fn checksum_bitwise(bytes: &[u8]) -> u16 {
        let mut crc = 0u16;
        for &byte in bytes {
            crc ^= u16::from(byte) << 8;
            for _ in 0..8 {
                crc = if crc & 0x8000 != 0 { (crc << 1) ^ POLYNOMIAL } else { crc << 1 };
            }
        }
        crc
    }

    #[test]
    fn check_value_of_123456789_is_0xfee8() {
        assert_eq!(checksum(b"123456789"), 0xFEE8);
    }

    #[test]
    fn e_manual_ping_example_crc_is_0x4e19() {
        // Ping ID 1: FF FF FD 00 01 03 00 01, CRC bytes 19 4E (little-endian).
        assert_eq!(checksum(&[0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01]), 0x4E19);
    }

    #[test]
    fn running_crc_equals_crc_of_the_concatenation() {
        let data: Vec<u8> = (0..=255u8).collect();
        for split in [0, 1, 7, 128, 255, 256] {
            let (a, b) = data.split_at(split);
            assert_eq!(update(checksum(a), b), checksum(&data), "split at {split}");
        }
    }

    #[test]
    fn table_matches_the_bitwise_definition() {
        let data: Vec<u8> = (0..1000u32).map(|i| (i * 7919 % 251) as u8).collect();
        assert_eq!(checksum(&data), checksum_bitwise(&data));
        assert_eq!(checksum(&[]), 0);
    }
}
