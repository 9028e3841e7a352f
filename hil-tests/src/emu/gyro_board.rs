//! The serial ADC board with the QRS14 on one input, as a sans-IO state machine: command bytes in, reply and frame
//! bytes out, each with the world time at which it leaves the board's UART.
//!
//! It behaves as the protocol of the `gyro_adc` crate says a board does, with what real boards add: its own
//! crystal (an offset and a rate error against world time), a UART that takes time per byte, a transmit latency
//! that jitters (USB adapters buffer), overruns when the UART falls behind, and faults on demand (dropped frames,
//! corrupted bytes).

use crate::sensors::gyro::{GyroSensor, GyroSensorParams};
use gyro_adc::{command::RATE_RANGE_HZ, Command, Flags, Identity, Line, LineReader, Reply, SampleFrame};
use locd_types::Truth;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Exp};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Longest command line the board accepts.
const MAX_COMMAND_LEN: usize = 64;
/// Bytes waiting in the UART beyond which the board skips samples (and flags the overrun).
const TX_BACKLOG_LIMIT: usize = 512;

/// The board as a scenario may set it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GyroBoardParams {
    /// Model string of the `ID` reply.
    pub model: String,
    /// Analog inputs the board has (1 to 8).
    pub inputs: u8,
    /// The input the gyro is wired to.
    pub gyro_input: u8,
    /// Voltage on the other inputs.
    pub other_inputs_v: f64,
    /// Board clock reading at world time 0, microseconds (a board that has been on for a while; wraps at 2^32).
    pub board_time_at_start_us: u32,
    /// How fast the board's crystal runs against world time, ppm (positive: board time runs ahead).
    pub clock_error_ppm: f64,
    /// UART speed, baud (10 bits per byte on the wire).
    pub baud: u32,
    /// Fixed part of the delay from sample to transmission, seconds.
    pub latency_s: f64,
    /// Mean of the exponentially distributed extra delay, seconds.
    pub jitter_mean_s: f64,
    pub sensor: GyroSensorParams,
    pub seed: u64,
}

impl Default for GyroBoardParams {
    fn default() -> Self {
        GyroBoardParams {
            model: "locd-emu QRS14 ADC12".into(),
            inputs: 4,
            gyro_input: 0,
            other_inputs_v: 1.25,
            // About 71 minutes after power-up: the board clock wraps 9 s into the run.
            board_time_at_start_us: 4_285_967_296,
            clock_error_ppm: 40.0,
            baud: 115_200,
            latency_s: 0.0005,
            jitter_mean_s: 0.001,
            sensor: GyroSensorParams::default(),
            seed: 0xb0a7d,
        }
    }
}

/// The board's own misbehaviour on demand, what needs its frame boundaries and sequence numbers. Probabilities
/// apply to each frame; the `*_next` counts to the next frames. Faults of the line itself (garbage, bit errors,
/// silence) are [`crate::emu::line`]'s, the same for every device.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoardFaults {
    /// A frame is lost on the wire (its sequence number is used, so the receiver sees the gap).
    pub drop_probability: f64,
    /// One bit of one byte of a frame flips on the wire.
    pub corrupt_probability: f64,
    /// The board fails to take a sample (the next frame carries the overrun flag).
    pub overrun_probability: f64,
    /// Drop this many of the next frames.
    pub drop_next: u32,
    /// Corrupt this many of the next frames.
    pub corrupt_next: u32,
}

/// What the board did, for tests to compare with what the driver saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BoardStats {
    /// Frames put on the wire, corrupted ones included.
    pub frames_sent: u64,
    pub frames_dropped: u64,
    pub frames_corrupted: u64,
    /// Samples skipped (fault or UART backlog).
    pub overruns: u64,
    pub commands: u64,
    /// Lines answered with `ERR`.
    pub refused: u64,
}

/// The emulated board.
#[derive(Clone, Debug)]
pub struct GyroBoard {
    params: GyroBoardParams,
    sensor: GyroSensor,
    faults: BoardFaults,
    rng: StdRng,
    jitter: Option<Exp<f64>>,
    lines: LineReader,
    rate_hz: u16,
    channels: u8,
    streaming: bool,
    seq: u8,
    /// Unwrapped board time of the next sample, microseconds.
    next_sample_us: f64,
    skipped_sample: bool,
    /// Bytes with the world time they have fully left the UART, in order.
    outbox: VecDeque<(f64, Vec<u8>)>,
    uart_free_at: f64,
    stats: BoardStats,
}

impl GyroBoard {
    pub fn new(params: GyroBoardParams) -> Self {
        let jitter = (params.jitter_mean_s > 0.0).then(|| Exp::new(1.0 / params.jitter_mean_s).expect("positive"));
        GyroBoard {
            sensor: GyroSensor::new(params.sensor.clone()),
            rng: StdRng::seed_from_u64(params.seed),
            jitter,
            faults: BoardFaults::default(),
            lines: LineReader::new(MAX_COMMAND_LEN),
            rate_hz: gyro_adc::command::DEFAULT_RATE_HZ,
            channels: gyro_adc::command::DEFAULT_CHANNELS,
            streaming: false,
            seq: 0,
            next_sample_us: 0.0,
            skipped_sample: false,
            outbox: VecDeque::new(),
            uart_free_at: 0.0,
            stats: BoardStats::default(),
            params,
        }
    }

    pub fn params(&self) -> &GyroBoardParams {
        &self.params
    }

    /// The gyro on the board's input (its true bias is what bias estimates are judged against).
    pub fn sensor(&self) -> &GyroSensor {
        &self.sensor
    }

    pub fn faults_mut(&mut self) -> &mut BoardFaults {
        &mut self.faults
    }

    pub fn stats(&self) -> BoardStats {
        self.stats
    }

    pub fn is_streaming(&self) -> bool {
        self.streaming
    }

    pub fn rate_hz(&self) -> u16 {
        self.rate_hz
    }

    pub fn channels(&self) -> u8 {
        self.channels
    }

    /// The board's unwrapped clock at world time `t`, microseconds.
    fn board_us_at(&self, t: f64) -> f64 {
        f64::from(self.params.board_time_at_start_us) + t * 1e6 * (1.0 + self.params.clock_error_ppm * 1e-6)
    }

    /// The world time at which the board clock reads `board_us` (unwrapped).
    fn world_at(&self, board_us: f64) -> f64 {
        (board_us - f64::from(self.params.board_time_at_start_us)) / (1e6 * (1.0 + self.params.clock_error_ppm * 1e-6))
    }

    /// The identity this board reports.
    pub fn identity(&self) -> Identity {
        let e = &self.params.sensor.electrical;
        Identity {
            model: self.params.model.clone(),
            bits: e.bits,
            vref_mv: (e.vref_v * 1000.0).round() as u32,
            channels: self.params.inputs,
        }
    }

    /// Bytes from the host arrived at world time `now`.
    pub fn receive(&mut self, now: f64, bytes: &[u8]) {
        let mut lines = Vec::new();
        self.lines.push(bytes, &mut lines);
        for line in lines {
            self.stats.commands += 1;
            let reply = match line {
                Line::Overlong => Reply::Err("line too long".into()),
                Line::Text(text) => match Command::parse(&text) {
                    Ok(cmd) => self.execute(now, cmd),
                    Err(e) => Reply::Err(e.to_string()),
                },
            };
            if matches!(reply, Reply::Err(_)) {
                self.stats.refused += 1;
            }
            self.transmit(now, reply.to_bytes());
        }
    }

    fn execute(&mut self, now: f64, cmd: Command) -> Reply {
        match cmd {
            Command::Identify => Reply::Identity(self.identity()),
            Command::SetRate(hz) if RATE_RANGE_HZ.contains(&hz) => {
                self.rate_hz = hz;
                Reply::Ok
            }
            Command::SetRate(hz) => Reply::Err(format!(
                "rate {hz} out of range {}..{}",
                RATE_RANGE_HZ.start(),
                RATE_RANGE_HZ.end()
            )),
            Command::SetChannels(n) if (1..=self.params.inputs).contains(&n) => {
                self.channels = n;
                Reply::Ok
            }
            Command::SetChannels(n) => Reply::Err(format!("{n} channels: this board has 1..{}", self.params.inputs)),
            Command::Start => {
                if !self.streaming {
                    self.streaming = true;
                    self.seq = 0;
                    self.skipped_sample = false;
                    self.next_sample_us = self.board_us_at(now) + self.period_us();
                }
                Reply::Ok
            }
            Command::Stop => {
                self.streaming = false;
                Reply::Ok
            }
        }
    }

    fn period_us(&self) -> f64 {
        1e6 / f64::from(self.rate_hz)
    }

    /// Queues bytes that are ready at `ready`: they leave the UART after whatever is ahead of them, at the baud rate.
    fn transmit(&mut self, ready: f64, bytes: Vec<u8>) {
        let start = ready.max(self.uart_free_at);
        let done = start + bytes.len() as f64 * 10.0 / f64::from(self.params.baud);
        self.uart_free_at = done;
        self.outbox.push_back((done, bytes));
    }

    fn backlog(&self) -> usize {
        self.outbox.iter().map(|(_, b)| b.len()).sum()
    }

    /// The world time at which the board next has something to do (a sample to take or bytes to deliver).
    pub fn next_event_time(&self) -> Option<f64> {
        let sample = self.streaming.then(|| self.world_at(self.next_sample_us));
        let send = self.outbox.front().map(|(t, _)| *t);
        match (sample, send) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Runs the board up to world time `now` with the robot's true motion, returning the bytes that have left the
    /// UART by then.
    pub fn poll(&mut self, now: f64, truth: &Truth) -> Vec<u8> {
        while self.streaming && self.world_at(self.next_sample_us) <= now {
            let sample_us = self.next_sample_us;
            self.next_sample_us += self.period_us();
            self.take_sample(sample_us, truth.yaw_rate);
        }
        let mut out = Vec::new();
        while self.outbox.front().is_some_and(|(t, _)| *t <= now) {
            if let Some((_, bytes)) = self.outbox.pop_front() {
                out.extend(bytes);
            }
        }
        out
    }

    fn take_sample(&mut self, sample_us: f64, yaw_rate: f64) {
        let t = self.world_at(sample_us);
        let overrun =
            self.faults.overrun_probability > 0.0 && self.rng.random_bool(self.faults.overrun_probability.min(1.0));
        if overrun || self.backlog() > TX_BACKLOG_LIMIT {
            self.stats.overruns += 1;
            self.skipped_sample = true;
            return;
        }
        let e = self.params.sensor.electrical;
        let other = (self.params.other_inputs_v / e.vref_v * f64::from(e.full_scale_counts())).round() as u16;
        let mut samples = [other; gyro_adc::MAX_CHANNELS];
        let gyro = self.sensor.sample(t, yaw_rate);
        if let Some(s) = samples.get_mut(usize::from(self.params.gyro_input)) {
            *s = gyro;
        }
        let samples = &samples[..usize::from(self.channels)];
        let saturated = samples.iter().any(|&c| c == 0 || c >= e.full_scale_counts());
        let flags = Flags::new(self.skipped_sample, saturated);
        self.skipped_sample = false;
        let board_time = (sample_us.floor() as u64 % (1u64 << 32)) as u32;
        let Some(frame) = SampleFrame::new(self.seq, flags, board_time, samples) else {
            return;
        };
        self.seq = self.seq.wrapping_add(1);

        if self.faults.drop_next > 0 || self.chance(self.faults.drop_probability) {
            self.faults.drop_next = self.faults.drop_next.saturating_sub(1);
            self.stats.frames_dropped += 1;
            return;
        }
        let mut bytes = frame.to_bytes();
        if self.faults.corrupt_next > 0 || self.chance(self.faults.corrupt_probability) {
            self.faults.corrupt_next = self.faults.corrupt_next.saturating_sub(1);
            let at = self.rng.random_range(0..bytes.len());
            bytes[at] ^= 1 << self.rng.random_range(0..8);
            self.stats.frames_corrupted += 1;
        }
        let delay = self.params.latency_s + self.jitter.map_or(0.0, |j| j.sample(&mut self.rng));
        self.transmit(t + delay, bytes);
        self.stats.frames_sent += 1;
    }

    fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && self.rng.random_bool(p.min(1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gyro_adc::{Decoder, Event};

    fn at_rest() -> Truth {
        Truth::default()
    }

    /// Runs the board to `until` in 1 ms steps, decoding what it sends.
    fn run(board: &mut GyroBoard, from: f64, until: f64, decoder: &mut Decoder) -> Vec<(f64, Event)> {
        let mut events = Vec::new();
        let mut t = from;
        while t <= until {
            let bytes = board.poll(t, &at_rest());
            for e in decoder.feed(&bytes) {
                events.push((t, e));
            }
            t += 0.001;
        }
        events
    }

    #[test]
    fn answers_commands_and_streams_at_the_commanded_rate() {
        let mut board = GyroBoard::new(GyroBoardParams {
            board_time_at_start_us: u32::MAX - 500_000,
            ..GyroBoardParams::default()
        });
        let mut d = Decoder::new();
        board.receive(0.0, b"ID?\r\nRATE 200\r\nCH 2\r\nSTART\r\n");
        let events = run(&mut board, 0.0, 2.0, &mut d);
        let replies: Vec<&Event> = events
            .iter()
            .map(|(_, e)| e)
            .filter(|e| matches!(e, Event::Reply(_)))
            .collect();
        assert_eq!(replies.len(), 4);
        assert!(
            matches!(replies[0], Event::Reply(Reply::Identity(id)) if id.bits == 12 && id.vref_mv == 5000 && id.channels == 4)
        );
        assert!(replies[1..].iter().all(|e| **e == Event::Reply(Reply::Ok)));
        let frames: Vec<SampleFrame> = events
            .iter()
            .filter_map(|(_, e)| match e {
                Event::Frame { frame, .. } => Some(*frame),
                _ => None,
            })
            .collect();
        assert!((399..=400).contains(&frames.len()), "{} frames", frames.len());
        assert_eq!(frames[0].seq, 0);
        assert!(frames.iter().all(|f| f.samples().len() == 2));
        // 1.25 V on the unused input.
        assert_eq!(frames[0].samples()[1], 1024);
        // Board time advances 5000 us per frame, 40 ppm fast, and wraps during the run.
        let steps: Vec<u32> = frames
            .windows(2)
            .map(|w| w[1].board_time_us.wrapping_sub(w[0].board_time_us))
            .collect();
        assert!(steps.iter().all(|&s| s == 5000), "{steps:?}");
        assert!(frames.iter().any(|f| f.board_time_us < 1_000_000));
        let s = d.stats();
        assert_eq!((s.rejects(), s.lost_frames, s.junk_bytes), (0, 0, 0));
    }

    #[test]
    fn refuses_bad_commands() {
        let mut board = GyroBoard::new(GyroBoardParams::default());
        board.receive(0.0, b"RATE 5\r\nCH 9\r\nJUMP\r\n");
        board.receive(0.0, &[b'X'; 100]);
        board.receive(0.0, b"\r\n");
        let mut d = Decoder::new();
        let events = d.feed(&board.poll(1.0, &at_rest()));
        assert_eq!(events.len(), 4);
        assert!(
            events.iter().all(|e| matches!(e, Event::Reply(Reply::Err(_)))),
            "{events:?}"
        );
        assert_eq!(board.stats().refused, 4);
        assert_eq!(board.rate_hz(), 100);
        assert!(!board.is_streaming());
    }

    #[test]
    fn faults_show_up_as_rejects_and_gaps() {
        let mut board = GyroBoard::new(GyroBoardParams::default());
        board.receive(0.0, b"START\r\n");
        let mut d = Decoder::new();
        run(&mut board, 0.0, 1.0, &mut d);
        board.faults_mut().drop_next = 3;
        board.faults_mut().corrupt_next = 2;
        run(&mut board, 1.001, 2.0, &mut d);
        board.receive(2.0, b"STOP\r\n");
        run(&mut board, 2.001, 2.1, &mut d);
        let s = d.stats();
        let b = board.stats();
        assert_eq!((b.frames_dropped, b.frames_corrupted), (3, 2));
        assert_eq!(s.lost_frames, 5);
        assert_eq!(s.frames, b.frames_sent - 2);
        assert!(s.rejected_frames + s.junk_bytes + s.bad_lines >= 2);
    }

    #[test]
    fn transmit_timing_has_jitter_but_keeps_order() {
        let mut board = GyroBoard::new(GyroBoardParams::default());
        board.receive(0.0, b"START\r\n");
        let mut arrivals = Vec::new();
        let mut d = Decoder::new();
        for (t, e) in run(&mut board, 0.0, 5.0, &mut d) {
            if let Event::Frame { .. } = e {
                arrivals.push(t);
            }
        }
        let gaps: Vec<f64> = arrivals.windows(2).map(|w| w[1] - w[0]).collect();
        let min = gaps.iter().cloned().fold(f64::INFINITY, f64::min);
        let max = gaps.iter().cloned().fold(0.0, f64::max);
        assert!(max - min > 0.003, "no jitter: {min}..{max}");
        assert_eq!(d.stats().lost_frames, 0);
    }

    #[test]
    fn overruns_when_the_uart_cannot_keep_up() {
        // 1000 Hz of 8-channel frames is 27 kB/s, more than 115200 baud carries.
        let mut board = GyroBoard::new(GyroBoardParams {
            inputs: 8,
            ..GyroBoardParams::default()
        });
        board.receive(0.0, b"RATE 1000\r\nCH 8\r\nSTART\r\n");
        let mut d = Decoder::new();
        run(&mut board, 0.0, 3.0, &mut d);
        assert!(board.stats().overruns > 1000, "{:?}", board.stats());
        assert!(d.stats().overruns > 100);
        assert_eq!(d.stats().lost_frames, 0);
    }
}
