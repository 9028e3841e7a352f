//! The P2OS packet checksum.

/// Checksum of a packet body, the bytes from the command/type byte through the last payload byte.
///
/// The body is summed as big-endian 16-bit words (first byte high) with wrap-around; a leftover odd byte is XORed
/// into the low byte rather than added. On the wire the result is sent high byte first, unlike every other integer.
pub fn checksum(body: &[u8]) -> u16 {
    let mut pairs = body.chunks_exact(2);
    let mut sum: u16 = 0;
    for pair in &mut pairs {
        sum = sum.wrapping_add(u16::from_be_bytes([pair[0], pair[1]]));
    }
    if let [odd] = pairs.remainder() {
        sum ^= u16::from(*odd);
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_manuals_enable_example() {
        // FA FB 06 | 04 3B 01 00 | 05 3B
        assert_eq!(checksum(&[0x04, 0x3B, 0x01, 0x00]), 0x053B);
    }

    #[test]
    fn an_odd_byte_is_xored_not_added() {
        // 0x0102 + (0x03 xor) = 0x0101 ^ ... : 0x0102 ^ 0x0003 = 0x0101
        assert_eq!(checksum(&[0x01, 0x02, 0x03]), 0x0101);
        assert_eq!(checksum(&[0x00]), 0x0000);
        assert_eq!(checksum(&[0x01]), 0x0001);
        // 0xFF ^ 0x0100 would differ from 0xFF + 0x0100 only when there is a carry; use one.
        assert_eq!(checksum(&[0x00, 0xFF, 0xFF]), 0x00FF ^ 0x00FF);
    }

    #[test]
    fn words_wrap_around() {
        assert_eq!(checksum(&[0xFF, 0xFF, 0x00, 0x02]), 0x0001);
    }

    #[test]
    fn the_sync2_reply_example() {
        let mut body = vec![0x02];
        for s in ["AMRISim", "Pioneer", "p2at"] {
            body.extend_from_slice(s.as_bytes());
            body.push(0);
        }
        assert_eq!(checksum(&body), 0xE6BA);
    }
}
