//! A real receiver's capture played onto the GPS pty (`locd-emu --gps-capture FILE`), as `gpsfake` plays a log:
//! the bytes exactly as captured, either at the line's rate or at the receiver's own pace.
//!
//! - [`Pace::Baud`]: reads of 64 bytes, each written when its last byte would have arrived at the baud rate
//!   (`locd_types::serial_line`, the timing `locd replay --capture` gives the same capture).
//! - [`Pace::Realtime`]: each frame at its epoch's receiver time (the header time of a NovAtel position, velocity
//!   or time log, the UTC time of an NMEA sentence) after the first epoch's, so a 1 Hz capture plays at 1 Hz. Bytes between frames go with the
//!   frame they precede; a frame without a time (responses, prompts, sentences without one) goes with the epoch
//!   before it; time running backwards (a day's end in NMEA, or a mix of GPS and UTC times) keeps the pace from
//!   there on.

use crate::pty::PtyDevice;
use locd_types::serial_line::{paced_reads, READ_BYTES};
use novatel::framer::Framer;
use novatel::message::{decode_frame, Message};
use novatel::nmea_sentences::NmeaMessage;
use std::time::Duration;

/// How a capture is paced.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Pace {
    Baud,
    Realtime,
}

/// One write: when, after the start of the playback, and what.
#[derive(Clone, Debug, PartialEq)]
pub struct TimedWrite {
    pub at: Duration,
    pub bytes: Vec<u8>,
}

/// The receiver time of a frame, seconds (GPS time for NovAtel's position, velocity and time logs, of day for
/// NMEA), if it has one. Other logs are left out: a receiver stamps some (almanac, ephemerides, status "on
/// changed") with the time they were made, not the epoch they are sent in.
fn receiver_time(message: &Message) -> Option<f64> {
    let header = match message {
        Message::BestPos(h, _)
        | Message::BestVel(h, _)
        | Message::Time(h, _)
        | Message::InsPva(h, _)
        | Message::InsPvaX(h, _)
        | Message::BestUtm(h, _) => Some(h),
        _ => None,
    };
    if let Some(h) = header {
        // Week 0: a log sent before the receiver knew the time (VERSION at start-up, for one).
        return (h.week > 0).then(|| f64::from(h.week) * 604_800.0 + f64::from(h.milliseconds) / 1000.0);
    }
    match message {
        Message::Nmea(NmeaMessage::Gga(s)) => s.time,
        Message::Nmea(NmeaMessage::Rmc(s)) => s.time,
        Message::Nmea(NmeaMessage::Gst(s)) => s.time,
        Message::Nmea(NmeaMessage::Zda(s)) => s.time,
        _ => None,
    }
}

/// The writes that play `capture` at `pace` (`baud` for [`Pace::Baud`]).
pub fn schedule(capture: &[u8], pace: Pace, baud: u32) -> Vec<TimedWrite> {
    match pace {
        Pace::Baud => paced_reads(capture, baud, READ_BYTES)
            .map(|(t, bytes)| TimedWrite {
                at: Duration::from_secs_f64(t),
                bytes: bytes.to_vec(),
            })
            .collect(),
        Pace::Realtime => realtime_schedule(capture),
    }
}

fn realtime_schedule(capture: &[u8]) -> Vec<TimedWrite> {
    let mut framer = Framer::new();
    let mut writes: Vec<TimedWrite> = Vec::new();
    // Receiver time of the playback's start, and the offset of the latest epoch.
    let mut origin: Option<f64> = None;
    let mut at = 0.0f64;
    let mut start = 0;
    for end in 1..=capture.len() {
        let frames = framer.feed(&capture[end - 1..end]);
        if frames.is_empty() && end < capture.len() {
            continue;
        }
        for frame in &frames {
            let Some(t) = decode_frame(frame).ok().as_ref().and_then(receiver_time) else {
                continue;
            };
            let from = *origin.get_or_insert(t);
            if t - from >= at {
                at = t - from;
            } else {
                // Backwards: this epoch stays where the last one was, and the pace goes on from it.
                origin = Some(t - at);
            }
        }
        let bytes = &capture[start..end];
        start = end;
        let at = Duration::from_secs_f64(at);
        match writes.last_mut() {
            Some(last) if last.at == at => last.bytes.extend_from_slice(bytes),
            _ => writes.push(TimedWrite {
                at,
                bytes: bytes.to_vec(),
            }),
        }
    }
    writes
}

/// Writes `schedule` onto `device`, discarding whatever the client sends (set-up commands go unanswered, as a
/// capture cannot answer them). Returns once everything is written.
pub async fn play(device: &PtyDevice, schedule: &[TimedWrite]) -> std::io::Result<()> {
    let start = tokio::time::Instant::now();
    let mut sink = [0u8; 256];
    for write in schedule {
        let due = start + write.at;
        // Reading fails while no client has the port open; it is tried again after the next write.
        let mut reading = true;
        loop {
            tokio::select! {
                _ = tokio::time::sleep_until(due) => break,
                read = device.read(&mut sink), if reading => reading = matches!(read, Ok(n) if n > 0),
            }
        }
        device.write_all(&write.bytes).await?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn capture(name: &str) -> Vec<u8> {
        std::fs::read(format!(
            "{}/../drivers/novatel/tests/data/{name}",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap()
    }

    #[test]
    fn at_the_baud_rate_the_bytes_take_the_lines_time() {
        let bytes = capture("gavlab/ParsingData.GPS");
        let writes = schedule(&bytes, Pace::Baud, 115_200);
        let all: Vec<u8> = writes.iter().flat_map(|w| w.bytes.clone()).collect();
        assert_eq!(all, bytes);
        let span = writes.last().unwrap().at.as_secs_f64();
        assert!((span - bytes.len() as f64 * 10.0 / 115_200.0).abs() < 1e-6, "{span}");
    }

    #[test]
    fn in_real_time_a_1_hz_capture_plays_at_1_hz() {
        let name = "gavlab/ParsingData.GPS";
        let bytes = capture(name);
        let writes = schedule(&bytes, Pace::Realtime, 115_200);
        let all: Vec<u8> = writes.iter().flat_map(|w| w.bytes.clone()).collect();
        assert_eq!(all, bytes, "{name}: every byte, in order");
        // 84 epochs over 83 s (the BESTPOS logs span 82 s; other logs of the last epoch come a second later).
        let span = writes.last().unwrap().at.as_secs_f64();
        assert!((82.0..=84.0).contains(&span), "{name}: {span} s");
        let steps: Vec<f64> = writes.windows(2).map(|w| (w[1].at - w[0].at).as_secs_f64()).collect();
        assert!(steps.iter().all(|s| *s > 0.0 && *s <= 1.0 + 1e-9), "{name}: {steps:?}");
        assert!(writes.len() >= 83, "{name}: {} writes", writes.len());
    }

    #[test]
    fn nmea_plays_at_its_utc_times() {
        let sentence = |time: &str| {
            let body = format!("GPGGA,{time},3400.0000,N,11800.0000,W,1,08,1.0,10.0,M,0.0,M,,");
            let sum = body.bytes().fold(0u8, |a, b| a ^ b);
            format!("${body}*{sum:02X}\r\n")
        };
        let text: String = ["120000.00", "120001.00", "120003.00"].map(sentence).concat();
        let writes = schedule(text.as_bytes(), Pace::Realtime, 9600);
        let at: Vec<f64> = writes.iter().map(|w| w.at.as_secs_f64()).collect();
        assert_eq!(at, [0.0, 1.0, 3.0], "{writes:?}");
    }
}
