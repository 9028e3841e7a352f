//! From an emulator's write log to the frames it sent: when each left the device, and the daemon-side time at which
//! a pose counts as including it.

use std::time::Instant;

use gyro_adc::{BoardClock, BoardClockConfig};

/// One device frame (or GPS epoch) as the benchmark tracks it.
#[derive(Clone, Copy, Debug)]
pub struct SentFrame {
    /// When the write holding its last byte returned.
    pub written: Instant,
    /// A pose whose `t` (on this process's clock) has reached this instant includes the frame.
    pub included_at: Instant,
}

/// SIPs (standard server information packets) in the robot's write log. The daemon stamps a SIP with the time its
/// bytes were read, so a pose includes it once its `t` reaches the write.
pub fn sips(log: &[(Instant, Vec<u8>)]) -> Vec<SentFrame> {
    let mut decoder = p2os::Decoder::new();
    let mut out = Vec::new();
    for (at, bytes) in log {
        decoder.push(bytes);
        while let Some(frame) = decoder.next_frame() {
            if p2os::StandardSip::is_sip_type(frame.kind) {
                out.push(SentFrame {
                    written: *at,
                    included_at: *at,
                });
            }
        }
    }
    out
}

/// Sample frames in the gyro board's write log. The daemon maps each sample's board time onto its clock along the
/// lower envelope of arrival minus board time ([`BoardClock`]); the same mapping over the write instants gives the
/// instant a pose's `t` reaches when it includes the sample (arrival can only be later than the write, so this is
/// at or before the daemon's own mapping).
pub fn gyro_frames(log: &[(Instant, Vec<u8>)], origin: Instant) -> Vec<SentFrame> {
    let mut decoder = gyro_adc::Decoder::new();
    let mut clock = BoardClock::new(BoardClockConfig::default());
    let mut raw = Vec::new();
    let mut events = Vec::new();
    for (at, bytes) in log {
        decoder.push(bytes, &mut events);
        for e in events.drain(..) {
            if let gyro_adc::Event::Frame { frame, .. } = e {
                raw.push((frame.board_time_us, *at));
            }
        }
    }
    // One online pass, as the daemon maps its samples (it cannot know later arrivals either).
    raw.iter()
        .map(|(board, at)| {
            let mapped = clock.map(*board, at.duration_since(origin).as_secs_f64());
            SentFrame {
                written: *at,
                included_at: origin + std::time::Duration::from_secs_f64(mapped.max(0.0)),
            }
        })
        .collect()
}

/// The GPS epochs in a receiver's write log: every log and sentence of one epoch carries the same time (NMEA UTC of
/// day, NovAtel GPS milliseconds); an epoch has been sent when the write holding its last frame returned, and the
/// daemon stamps the fix with that frame's read time. Frames without a time (VTG) belong to the epoch before them.
pub fn gps_epochs(log: &[(Instant, Vec<u8>)]) -> Vec<SentFrame> {
    let mut framer = novatel::Framer::new();
    let mut out: Vec<SentFrame> = Vec::new();
    let mut current: Option<(u64, Instant)> = None;
    for (at, bytes) in log {
        framer.push(bytes);
        while let Some(frame) = framer.next_frame() {
            let Some(key) = epoch_key(&frame) else {
                if let Some((_, last)) = current.as_mut() {
                    *last = *at;
                }
                continue;
            };
            match current {
                Some((k, last)) if k != key => {
                    out.push(SentFrame {
                        written: last,
                        included_at: last,
                    });
                    current = Some((key, *at));
                }
                _ => current = Some((key, *at)),
            }
        }
    }
    // The last epoch may still have been incomplete; it is left out.
    out
}

/// The epoch a frame belongs to, in milliseconds (GPS week milliseconds or UTC milliseconds of day).
fn epoch_key(frame: &novatel::Frame) -> Option<u64> {
    use novatel::nmea_sentences::NmeaMessage;
    use novatel::Message;
    match novatel::decode_frame(frame).ok()? {
        Message::Nmea(NmeaMessage::Gga(g)) => g.time,
        Message::Nmea(NmeaMessage::Rmc(r)) => r.time,
        Message::Nmea(NmeaMessage::Gst(g)) => g.time,
        Message::Nmea(NmeaMessage::Zda(z)) => z.time,
        other => other.header().map(|h| f64::from(h.milliseconds) / 1000.0),
    }
    .map(|s| (s * 1000.0).round() as u64)
}
