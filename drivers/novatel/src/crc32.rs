//! The two integrity checks a NovAtel port uses: NovAtel's CRC-32 (OEM4+ binary and ASCII logs) and the 8-bit XOR
//! (NMEA sentences, OEM3 `$POSA`-style logs, and OEM3 binary messages).

/// NovAtel's CRC-32: the reflected 0x04C11DB7 polynomial with init 0 and no final XOR (APN-030). Unlike zlib's CRC-32
/// it has no init/xorout of all ones, so the CRC of a message followed by its own little-endian CRC is 0.
pub const NOVATEL_CRC32: crc::Algorithm<u32> = crc::Algorithm {
    width: 32,
    poly: 0x04C1_1DB7,
    init: 0,
    refin: true,
    refout: true,
    xorout: 0,
    check: 0x2DFD_2D88,
    residue: 0,
};

static CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&NOVATEL_CRC32);

/// NovAtel CRC-32 of `data`.
pub fn crc32(data: &[u8]) -> u32 {
    CRC.checksum(data)
}

/// XOR of every byte: the NMEA checksum of the text between `$` and `*`, and the OEM3 binary check (the XOR of a
/// whole valid OEM3 message, its checksum byte included, is 0).
pub fn xor8(data: &[u8]) -> u8 {
    data.iter().fold(0, |acc, b| acc ^ b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value_of_the_catalogue() {
        assert_eq!(crc32(b"123456789"), 0x2DFD_2D88);
    }

    #[test]
    fn inspvaa_example_from_a_real_receiver() {
        // The CRC covers the text strictly between '#' and '*'.
        let body = "INSPVAA,COM1,0,31.0,FINESTEERING,1264,144088.000,02040000,5615,1541;1264,144088.002284950,51.116827527,-114.037738908,401.191547167,354.846489850,108.429407241,-10.837482850,1.116219952,-3.476059035,7.372686190,INS_ALIGNMENT_COMPLETE";
        assert_eq!(crc32(body.as_bytes()), 0xa2913d36);
    }

    #[test]
    fn message_followed_by_its_crc_has_zero_residue() {
        let mut m = b"any message at all".to_vec();
        let c = crc32(&m);
        m.extend_from_slice(&c.to_le_bytes());
        assert_eq!(crc32(&m), 0);
    }

    #[test]
    fn nmea_xor_of_posa_example() {
        let s = "POSA,637,511251.00,51.11161847,-114.03922149,1072.436,-16.198,61,26.636,6.758,78.459,0";
        assert_eq!(xor8(s.as_bytes()), 0x12);
    }
}
