//! The host's set-up of a board, as a state machine with time passed in.
//!
//! ```text
//! STOP → ID? → RATE <hz> → CH <n> → START → done (identity)
//!   each: wait for its reply; no reply in time: send it again, up to `retries` more times
//!   ERR <reason> to any of them: refused
//! ```
//!
//! `STOP` comes first because the board may still be streaming from a previous host. Use it like `p2os::Client`:
//! write what [`Setup::poll_transmit`] hands out, feed every reply the decoder finds to [`Setup::handle_reply`] and
//! wake-ups to [`Setup::handle_timeout`] at [`Setup::poll_timeout`], and act on [`Setup::poll_event`].

use crate::command::{Command, Identity, Reply};
use std::collections::VecDeque;
use std::time::Duration;

/// Time since an arbitrary epoch of the caller's choosing.
pub type Time = Duration;

/// What the set-up asks of the board and how patiently.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SetupConfig {
    /// Sample rate for `RATE`, Hz.
    pub rate_hz: u16,
    /// Channels per frame for `CH`.
    pub channels: u8,
    /// How long to wait for each reply.
    pub reply_timeout: Duration,
    /// Extra attempts of each command before the set-up counts as failed.
    pub retries: u32,
}

/// Why a set-up failed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SetupError {
    /// The board answered `ERR`: a setting it cannot do.
    #[error("board refused `{command}`: {reason}")]
    Refused { command: Command, reason: String },
    /// No reply to any attempt.
    #[error("no reply to `{command}` after {attempts} attempts of {} s", timeout.as_secs_f64())]
    Unanswered {
        command: Command,
        attempts: u32,
        timeout: Duration,
    },
}

/// Something the set-up reports.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SetupEvent {
    /// `command` went unanswered and is sent again, as attempt `attempt` (2 for the first resend).
    Resending {
        command: Command,
        attempt: u32,
    },
    /// `START` is about to go out: frames of the new stream restart at sequence 0, so the host's decoder must
    /// forget the old stream's sequence now (nothing of the old stream follows the reply to `STOP`).
    Starting,
    /// The board is streaming; this is what it says it is.
    Done(Identity),
    Failed(SetupError),
}

#[derive(Clone, Debug)]
enum Phase {
    Awaiting { step: usize, attempt: u32, deadline: Time },
    Done,
    Failed,
}

/// One set-up of one board, from `STOP` to streaming or failure.
#[derive(Clone, Debug)]
pub struct Setup {
    config: SetupConfig,
    phase: Phase,
    identity: Option<Identity>,
    transmit: VecDeque<Command>,
    events: VecDeque<SetupEvent>,
}

impl Setup {
    /// Starts a set-up at `now` (the `STOP` is ready in [`poll_transmit`](Setup::poll_transmit)).
    pub fn new(config: SetupConfig, now: Time) -> Self {
        let mut setup = Setup {
            config,
            phase: Phase::Failed,
            identity: None,
            transmit: VecDeque::new(),
            events: VecDeque::new(),
        };
        setup.send(0, 1, now);
        setup
    }

    fn command(&self, step: usize) -> Command {
        match step {
            0 => Command::Stop,
            1 => Command::Identify,
            2 => Command::SetRate(self.config.rate_hz),
            3 => Command::SetChannels(self.config.channels),
            _ => Command::Start,
        }
    }

    fn send(&mut self, step: usize, attempt: u32, now: Time) {
        let command = self.command(step);
        if command == Command::Start && attempt == 1 {
            self.events.push_back(SetupEvent::Starting);
        }
        self.transmit.push_back(command);
        self.phase = Phase::Awaiting {
            step,
            attempt,
            deadline: now + self.config.reply_timeout,
        };
    }

    fn fail(&mut self, error: SetupError) {
        self.phase = Phase::Failed;
        self.transmit.clear();
        self.events.push_back(SetupEvent::Failed(error));
    }

    /// A reply line the decoder found, read at `now`. Replies of the wrong kind (late answers to an earlier
    /// attempt) are skipped.
    pub fn handle_reply(&mut self, reply: Reply, now: Time) {
        let Phase::Awaiting { step, .. } = self.phase else {
            return;
        };
        let command = self.command(step);
        match (&command, reply) {
            (_, Reply::Err(reason)) => self.fail(SetupError::Refused { command, reason }),
            (Command::Identify, Reply::Identity(id)) => {
                self.identity = Some(id);
                self.advance(step, now);
            }
            (Command::Identify, Reply::Ok) | (_, Reply::Identity(_)) => {}
            (_, Reply::Ok) => self.advance(step, now),
        }
    }

    fn advance(&mut self, step: usize, now: Time) {
        if step < 4 {
            self.send(step + 1, 1, now);
            return;
        }
        self.phase = Phase::Done;
        // Step 1 is only left with an identity.
        if let Some(id) = self.identity.take() {
            self.events.push_back(SetupEvent::Done(id));
        }
    }

    /// Time has reached `now` (call at or after [`poll_timeout`](Setup::poll_timeout)).
    pub fn handle_timeout(&mut self, now: Time) {
        let Phase::Awaiting {
            step,
            attempt,
            deadline,
        } = self.phase
        else {
            return;
        };
        if now < deadline {
            return;
        }
        let command = self.command(step);
        if attempt > self.config.retries {
            self.fail(SetupError::Unanswered {
                command,
                attempts: attempt,
                timeout: self.config.reply_timeout,
            });
            return;
        }
        self.events.push_back(SetupEvent::Resending {
            command,
            attempt: attempt + 1,
        });
        self.send(step, attempt + 1, now);
    }

    /// When [`handle_timeout`](Setup::handle_timeout) must next be called, if ever.
    pub fn poll_timeout(&self) -> Option<Time> {
        match self.phase {
            Phase::Awaiting { deadline, .. } => Some(deadline),
            Phase::Done | Phase::Failed => None,
        }
    }

    /// The next command to write.
    pub fn poll_transmit(&mut self) -> Option<Command> {
        self.transmit.pop_front()
    }

    pub fn poll_event(&mut self) -> Option<SetupEvent> {
        self.events.pop_front()
    }

    /// The set-up has ended, streaming or failed.
    pub fn is_finished(&self) -> bool {
        matches!(self.phase, Phase::Done | Phase::Failed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> SetupConfig {
        SetupConfig {
            rate_hz: 100,
            channels: 2,
            reply_timeout: Duration::from_millis(500),
            retries: 3,
        }
    }

    fn ms(n: u64) -> Time {
        Duration::from_millis(n)
    }

    fn identity() -> Identity {
        Identity {
            model: "test board".into(),
            bits: 12,
            vref_mv: 5000,
            channels: 4,
        }
    }

    fn sent(setup: &mut Setup) -> Vec<Command> {
        std::iter::from_fn(|| setup.poll_transmit()).collect()
    }

    fn events(setup: &mut Setup) -> Vec<SetupEvent> {
        std::iter::from_fn(|| setup.poll_event()).collect()
    }

    #[test]
    fn each_reply_sends_the_next_command_and_start_ends_it_with_the_identity() {
        let mut s = Setup::new(config(), ms(0));
        assert_eq!(sent(&mut s), [Command::Stop]);
        assert_eq!(s.poll_timeout(), Some(ms(500)));
        s.handle_reply(Reply::Ok, ms(10));
        assert_eq!(sent(&mut s), [Command::Identify]);
        // An OK to `ID?` is a late answer to the STOP, not the identity.
        s.handle_reply(Reply::Ok, ms(15));
        assert_eq!(sent(&mut s), []);
        s.handle_reply(Reply::Identity(identity()), ms(20));
        assert_eq!(sent(&mut s), [Command::SetRate(100)]);
        s.handle_reply(Reply::Ok, ms(30));
        assert_eq!(sent(&mut s), [Command::SetChannels(2)]);
        assert_eq!(events(&mut s), []);
        s.handle_reply(Reply::Ok, ms(40));
        assert_eq!(events(&mut s), [SetupEvent::Starting]);
        assert_eq!(sent(&mut s), [Command::Start]);
        assert_eq!(s.poll_timeout(), Some(ms(540)));
        s.handle_reply(Reply::Ok, ms(50));
        assert_eq!(events(&mut s), [SetupEvent::Done(identity())]);
        assert!(s.is_finished());
        assert_eq!(s.poll_timeout(), None);
        s.handle_reply(Reply::Ok, ms(60));
        assert_eq!((sent(&mut s), events(&mut s)), (vec![], vec![]));
    }

    #[test]
    fn an_unanswered_command_is_resent_at_each_timeout_then_fails() {
        let mut s = Setup::new(config(), ms(0));
        assert_eq!(sent(&mut s), [Command::Stop]);
        s.handle_timeout(ms(499));
        assert_eq!(sent(&mut s), []);
        for (attempt, at) in [(2, 500), (3, 1000), (4, 1500)] {
            s.handle_timeout(ms(at));
            assert_eq!(
                events(&mut s),
                [SetupEvent::Resending {
                    command: Command::Stop,
                    attempt
                }]
            );
            assert_eq!(sent(&mut s), [Command::Stop]);
            assert_eq!(s.poll_timeout(), Some(ms(at + 500)));
        }
        s.handle_timeout(ms(2000));
        let failed = events(&mut s);
        assert_eq!(
            failed,
            [SetupEvent::Failed(SetupError::Unanswered {
                command: Command::Stop,
                attempts: 4,
                timeout: ms(500)
            })]
        );
        let SetupEvent::Failed(e) = &failed[0] else {
            unreachable!()
        };
        assert_eq!(e.to_string(), "no reply to `STOP` after 4 attempts of 0.5 s");
        assert!(s.is_finished());
        assert_eq!(sent(&mut s), []);
    }

    #[test]
    fn a_retry_that_is_answered_goes_on() {
        let mut s = Setup::new(config(), ms(0));
        s.handle_reply(Reply::Ok, ms(5));
        assert_eq!(sent(&mut s), [Command::Stop, Command::Identify]);
        s.handle_timeout(ms(505));
        assert_eq!(sent(&mut s), [Command::Identify]);
        s.handle_reply(Reply::Identity(identity()), ms(600));
        assert_eq!(sent(&mut s), [Command::SetRate(100)]);
        assert_eq!(s.poll_timeout(), Some(ms(1100)));
    }

    #[test]
    fn err_refuses_the_set_up_with_the_boards_reason() {
        let mut s = Setup::new(config(), ms(0));
        s.handle_reply(Reply::Ok, ms(1));
        s.handle_reply(Reply::Identity(identity()), ms(2));
        s.handle_reply(Reply::Ok, ms(3));
        let _ = events(&mut s);
        s.handle_reply(Reply::Err("2 channels: this board has 1".into()), ms(4));
        let refused = SetupError::Refused {
            command: Command::SetChannels(2),
            reason: "2 channels: this board has 1".into(),
        };
        assert_eq!(
            refused.to_string(),
            "board refused `CH 2`: 2 channels: this board has 1"
        );
        assert_eq!(events(&mut s), [SetupEvent::Failed(refused)]);
        assert!(s.is_finished());
        s.handle_timeout(ms(10_000));
        assert_eq!(events(&mut s), []);
    }

    #[test]
    fn no_retries_fails_at_the_first_timeout() {
        let mut s = Setup::new(SetupConfig { retries: 0, ..config() }, ms(0));
        s.handle_timeout(ms(500));
        assert!(matches!(
            events(&mut s)[..],
            [SetupEvent::Failed(SetupError::Unanswered { attempts: 1, .. })]
        ));
    }
}
