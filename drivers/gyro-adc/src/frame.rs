//! The binary sample frame the board streams: layout, encoding and the check of one candidate frame.

use crate::crc::crc16;

/// The two bytes every frame starts with. 0xA5 is not ASCII, so a frame start never looks like a reply line.
pub const SYNC: [u8; 2] = [0xA5, 0x5A];
/// Channels a frame may carry.
pub const MAX_CHANNELS: usize = 8;
/// Bytes before the samples: sync, sequence, flags, board time, channel count.
pub const HEADER_LEN: usize = 9;
/// Offset of the channel count byte.
pub const CHANNEL_COUNT_OFFSET: usize = 8;
/// Bytes of the trailing CRC.
pub const CRC_LEN: usize = 2;
/// The longest frame (eight channels).
pub const MAX_FRAME_LEN: usize = frame_len(MAX_CHANNELS);

/// Total length of a frame carrying `channels` samples.
pub const fn frame_len(channels: usize) -> usize {
    HEADER_LEN + 2 * channels + CRC_LEN
}

/// The flags byte. Bits other than the two defined ones are sent as 0 and ignored on receipt (the CRC already
/// vouches for the frame, so a future board setting them must not make old hosts drop its data).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Flags(pub u8);

impl Flags {
    /// The board could not keep up and skipped at least one sample before this frame (the board time shows the gap;
    /// the sequence number does not, because it counts frames sent, not samples taken).
    pub const OVERRUN: u8 = 0x01;
    /// At least one channel of this frame is at the ADC's lower or upper rail.
    pub const SATURATED: u8 = 0x02;

    pub fn new(overrun: bool, saturated: bool) -> Self {
        Flags(if overrun { Self::OVERRUN } else { 0 } | if saturated { Self::SATURATED } else { 0 })
    }

    pub fn overrun(self) -> bool {
        self.0 & Self::OVERRUN != 0
    }

    pub fn saturated(self) -> bool {
        self.0 & Self::SATURATED != 0
    }
}

/// One sample frame: one ADC reading of each enabled channel, taken at one board time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SampleFrame {
    /// +1 per frame sent, wrapping 255 to 0.
    pub seq: u8,
    pub flags: Flags,
    /// Microseconds since the board started, wrapping at 2^32 (about 71.6 minutes).
    pub board_time_us: u32,
    count: u8,
    samples: [u16; MAX_CHANNELS],
}

/// Why a candidate frame at the start of a buffer is not a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// More bytes are needed to decide: `needed` is the total the candidate needs (at least).
    #[error("incomplete frame: {needed} bytes needed")]
    Incomplete { needed: usize },
    #[error("no sync pattern at the frame start")]
    NoSync,
    #[error("channel count {0} outside 1..=8")]
    BadChannelCount(u8),
    #[error("CRC mismatch: frame says {stated:#06x}, bytes give {computed:#06x}")]
    BadCrc { stated: u16, computed: u16 },
}

impl SampleFrame {
    /// A frame of the given samples; `None` when there are none or more than [`MAX_CHANNELS`].
    pub fn new(seq: u8, flags: Flags, board_time_us: u32, samples: &[u16]) -> Option<Self> {
        if samples.is_empty() || samples.len() > MAX_CHANNELS {
            return None;
        }
        let mut all = [0u16; MAX_CHANNELS];
        all[..samples.len()].copy_from_slice(samples);
        Some(SampleFrame {
            seq,
            flags,
            board_time_us,
            count: samples.len() as u8,
            samples: all,
        })
    }

    /// The channel readings, ADC counts right-aligned, channel 0 first.
    pub fn samples(&self) -> &[u16] {
        &self.samples[..self.count as usize]
    }

    /// The reading of one channel, if the frame carries it.
    pub fn channel(&self, index: usize) -> Option<u16> {
        self.samples().get(index).copied()
    }

    /// Length of this frame on the wire.
    pub fn wire_len(&self) -> usize {
        frame_len(self.count as usize)
    }

    /// Appends the frame's wire bytes to `out`.
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        let start = out.len();
        out.extend_from_slice(&SYNC);
        out.push(self.seq);
        out.push(self.flags.0);
        out.extend_from_slice(&self.board_time_us.to_le_bytes());
        out.push(self.count);
        for s in self.samples() {
            out.extend_from_slice(&s.to_le_bytes());
        }
        let crc = crc16(&out[start + SYNC.len()..]);
        out.extend_from_slice(&crc.to_le_bytes());
    }

    /// The frame's wire bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.wire_len());
        self.encode_into(&mut out);
        out
    }

    /// Checks the candidate frame at the start of `bytes`: sync, channel count, length, CRC, in that order, so a
    /// receiver knows as early as possible whether to wait or to drop a byte. On success returns the frame and its
    /// length.
    pub fn decode(bytes: &[u8]) -> Result<(SampleFrame, usize), FrameError> {
        for (i, &s) in SYNC.iter().enumerate() {
            match bytes.get(i) {
                None => return Err(FrameError::Incomplete { needed: HEADER_LEN }),
                Some(&b) if b != s => return Err(FrameError::NoSync),
                Some(_) => {}
            }
        }
        let Some(&count) = bytes.get(CHANNEL_COUNT_OFFSET) else {
            return Err(FrameError::Incomplete { needed: HEADER_LEN });
        };
        if count == 0 || count as usize > MAX_CHANNELS {
            return Err(FrameError::BadChannelCount(count));
        }
        let len = frame_len(count as usize);
        if bytes.len() < len {
            return Err(FrameError::Incomplete { needed: len });
        }
        let crc_at = len - CRC_LEN;
        let stated = u16::from_le_bytes([bytes[crc_at], bytes[crc_at + 1]]);
        let computed = crc16(&bytes[SYNC.len()..crc_at]);
        if stated != computed {
            return Err(FrameError::BadCrc { stated, computed });
        }
        let mut samples = [0u16; MAX_CHANNELS];
        for (i, s) in samples.iter_mut().take(count as usize).enumerate() {
            let at = HEADER_LEN + 2 * i;
            *s = u16::from_le_bytes([bytes[at], bytes[at + 1]]);
        }
        let frame = SampleFrame {
            seq: bytes[2],
            flags: Flags(bytes[3]),
            board_time_us: u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]),
            count,
            samples,
        };
        Ok((frame, len))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn worked_example_layout() {
        // seq 7, saturated, board time 0x01020304 us, one channel reading 2048 (0x0800).
        let frame = SampleFrame::new(7, Flags::new(false, true), 0x0102_0304, &[0x0800]).unwrap();
        let bytes = frame.to_bytes();
        let crc = crc16(&[0x07, 0x02, 0x04, 0x03, 0x02, 0x01, 0x01, 0x00, 0x08]);
        let mut expected = vec![0xA5, 0x5A, 0x07, 0x02, 0x04, 0x03, 0x02, 0x01, 0x01, 0x00, 0x08];
        expected.extend_from_slice(&crc.to_le_bytes());
        assert_eq!(bytes, expected);
        assert_eq!(bytes.len(), 13);
        assert_eq!(SampleFrame::decode(&bytes), Ok((frame, 13)));
    }

    #[test]
    fn decode_reports_what_is_wrong() {
        let bytes = SampleFrame::new(1, Flags::default(), 5, &[1, 2, 3]).unwrap().to_bytes();
        assert_eq!(
            SampleFrame::decode(&bytes[..1]),
            Err(FrameError::Incomplete { needed: 9 })
        );
        assert_eq!(
            SampleFrame::decode(&bytes[..10]),
            Err(FrameError::Incomplete { needed: 17 })
        );
        assert_eq!(SampleFrame::decode(&bytes[1..]), Err(FrameError::NoSync));
        let mut bad = bytes.clone();
        bad[8] = 9;
        assert_eq!(SampleFrame::decode(&bad), Err(FrameError::BadChannelCount(9)));
        bad[8] = 0;
        assert_eq!(SampleFrame::decode(&bad), Err(FrameError::BadChannelCount(0)));
        let mut bad = bytes.clone();
        bad[10] ^= 0x40;
        assert!(matches!(SampleFrame::decode(&bad), Err(FrameError::BadCrc { .. })));
    }

    #[test]
    fn new_rejects_bad_channel_counts() {
        assert!(SampleFrame::new(0, Flags::default(), 0, &[]).is_none());
        assert!(SampleFrame::new(0, Flags::default(), 0, &[0; 9]).is_none());
        assert_eq!(
            SampleFrame::new(0, Flags::default(), 0, &[0; 8]).unwrap().wire_len(),
            MAX_FRAME_LEN
        );
    }

    #[test]
    fn flags_bits() {
        assert!(Flags(0x01).overrun() && !Flags(0x01).saturated());
        assert!(Flags(0x02).saturated() && !Flags(0x02).overrun());
        assert_eq!(Flags::new(true, true).0, 0x03);
    }
}
