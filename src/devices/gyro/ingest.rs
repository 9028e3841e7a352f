//! Board bytes to yaw-rate samples: the pure half of the gyro task, shared with `locd replay`.

use crate::measurement::{GyroRate, GyroSource, Seconds};
use gyro_adc::{BoardClock, Conversion, Decoder, DecoderStats, Event, Reply};

/// What one chunk of board bytes yields.
#[derive(Clone, Debug, PartialEq)]
pub enum IngestEvent {
    Rate(GyroRate),
    Reply(Reply),
    /// A text line that is no reply (logged by the task, counted as a reject).
    BadLine(String),
}

/// Bytes from the board to yaw-rate samples: decoding, board-clock timing and conversion, with no I/O and no clock
/// (the receipt time is passed in), shared by the live task and the replay of raw recordings.
#[derive(Clone, Debug)]
pub struct GyroIngest {
    decoder: Decoder,
    clock: BoardClock,
    conversion: Conversion,
    channel: usize,
    missing_channel: u64,
    events: Vec<Event>,
}

impl GyroIngest {
    pub fn new(conversion: Conversion, channel: u8) -> Self {
        GyroIngest {
            decoder: Decoder::new(),
            clock: BoardClock::default(),
            conversion,
            channel: usize::from(channel),
            missing_channel: 0,
            events: Vec::new(),
        }
    }

    /// Decodes one chunk read at daemon time `t`; its samples, replies and bad lines are appended to `out`.
    pub fn push(&mut self, t: Seconds, bytes: &[u8], out: &mut Vec<IngestEvent>) {
        self.events.clear();
        self.decoder.push(bytes, &mut self.events);
        for event in self.events.drain(..) {
            match event {
                Event::Frame { frame, .. } => {
                    let sample_t = self.clock.map(frame.board_time_us, t);
                    let Some(counts) = frame.channel(self.channel) else {
                        self.missing_channel += 1;
                        continue;
                    };
                    let reading = self.conversion.reading(counts);
                    // The frame's flag covers all its channels, so it speaks for the gyro only when alone.
                    let flagged = frame.samples().len() == 1 && frame.flags.saturated();
                    out.push(IngestEvent::Rate(GyroRate {
                        t: sample_t,
                        rate: reading.dps,
                        saturated: reading.saturated || flagged,
                        source: GyroSource::Adc,
                    }));
                }
                Event::Reply(r) => out.push(IngestEvent::Reply(r)),
                Event::BadLine(l) => out.push(IngestEvent::BadLine(l)),
            }
        }
    }

    /// The board restarts its sequence numbers at `START`.
    pub fn forget_sequence(&mut self) {
        self.decoder.forget_sequence();
    }

    pub fn decoder_stats(&self) -> DecoderStats {
        self.decoder.stats()
    }

    /// Frames accepted.
    pub fn frames(&self) -> u64 {
        self.decoder.stats().frames
    }

    /// Frames and lines rejected, including frames without the configured channel.
    pub fn rejects(&self) -> u64 {
        self.decoder.stats().rejects() + self.missing_channel
    }

    /// Frames the sequence numbers show lost.
    pub fn lost(&self) -> u64 {
        self.decoder.stats().lost_frames
    }

    /// Host seconds per board second, as estimated (diagnostics).
    pub fn host_per_board(&self) -> f64 {
        self.clock.host_per_board()
    }
}
