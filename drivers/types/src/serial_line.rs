//! The timing of bytes on a serial line, shared by `locd replay --capture` (which stamps a capture's reads with it)
//! and the emulator's capture player (which writes them at it): 10 bits a byte (8N1), the line busy throughout.

use crate::Seconds;

/// Bytes per read: about what one read of a busy serial port returns.
pub const READ_BYTES: usize = 64;

/// `bytes` cut into reads of `read` bytes, each with the time its last byte arrives at `baud` from the first bit.
pub fn paced_reads(bytes: &[u8], baud: u32, read: usize) -> impl Iterator<Item = (Seconds, &[u8])> {
    let seconds_per_byte = 10.0 / f64::from(baud.max(1));
    let mut end = 0usize;
    bytes.chunks(read.max(1)).map(move |chunk| {
        end += chunk.len();
        (end as f64 * seconds_per_byte, chunk)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_end_at_the_line_rate() {
        let reads: Vec<_> = paced_reads(&[0u8; 150], 9600, 64).collect();
        let sizes: Vec<_> = reads.iter().map(|r| r.1.len()).collect();
        assert_eq!(sizes, [64, 64, 22]);
        assert!((reads[0].0 - 64.0 * 10.0 / 9600.0).abs() < 1e-12);
        assert!((reads[2].0 - 150.0 * 10.0 / 9600.0).abs() < 1e-12);
    }
}
