//! The host's set-up of a receiver, as a state machine with time passed in: the set-up commands one at a time,
//! each answer checked, an unanswered command sent again a few times (a receiver still starting up hears nothing).
//!
//! ```text
//! command 1 → answer (OK / error / prompt) → command 2 → ... → finished
//!   no answer in time: send it again, up to `retries` more times, then count it unanswered and go on
//! ```
//!
//! A refused or unanswered command does not stop the set-up: the rest may still give fixes. Use it like
//! `p2os::Client`: write what [`Setup::poll_transmit`] hands out, feed every decoded [`Message`] to
//! [`Setup::handle_message`] and wake-ups to [`Setup::handle_timeout`] at [`Setup::poll_timeout`], and act on
//! [`Setup::poll_event`]. Times are the caller's clock in seconds.

use crate::command::{Command, CommandOutcome, CommandTracker, Dialect};
use crate::message::Message;
use std::collections::VecDeque;

/// How the set-up talks and how patiently.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SetupConfig {
    pub dialect: Dialect,
    /// How long to wait for each answer, seconds.
    pub answer_timeout: f64,
    /// Extra attempts of an unanswered command.
    pub retries: u32,
}

/// Something the set-up reports.
#[derive(Clone, Debug, PartialEq)]
pub enum SetupEvent {
    /// `command` went unanswered on attempt `attempt` and is sent again.
    Resending {
        command: Command,
        attempt: u32,
    },
    Accepted(Command),
    /// The receiver's reason, e.g. `Message is invalid for this model`.
    Refused {
        command: Command,
        reason: String,
    },
    /// No answer to any attempt.
    Unanswered(Command),
}

/// One set-up of one receiver.
#[derive(Debug)]
pub struct Setup {
    config: SetupConfig,
    pending: VecDeque<Command>,
    tracker: CommandTracker,
    /// Attempts of the command in flight, and when its latest attempt was handed out.
    attempts: u32,
    sent_at: Option<f64>,
    events: VecDeque<SetupEvent>,
}

impl Setup {
    pub fn new(commands: Vec<Command>, config: SetupConfig) -> Self {
        Setup {
            config,
            pending: commands.into(),
            tracker: CommandTracker::new(config.dialect, config.answer_timeout),
            attempts: 0,
            sent_at: None,
            events: VecDeque::new(),
        }
    }

    /// The next command line to write (CR LF included), handed out at `now`; one at a time, once the previous one
    /// is answered.
    pub fn poll_transmit(&mut self, now: f64) -> Option<String> {
        if self.tracker.outstanding() > 0 {
            return None;
        }
        let command = self.pending.pop_front()?;
        self.attempts += 1;
        let line = command.encode(self.config.dialect);
        self.tracker.sent(command, now);
        self.sent_at = Some(now);
        Some(line)
    }

    /// A message decoded at `now`; answers are matched to the command in flight.
    pub fn handle_message(&mut self, message: &Message, now: f64) {
        if let Some((command, outcome)) = self.tracker.on_message(message) {
            self.answered(command, outcome);
        }
        self.handle_timeout(now);
    }

    /// Time has reached `now`: a command waiting longer than the timeout counts as unanswered.
    pub fn handle_timeout(&mut self, now: f64) {
        for (command, outcome) in self.tracker.expire(now) {
            self.answered(command, outcome);
        }
    }

    fn answered(&mut self, command: Command, outcome: CommandOutcome) {
        self.sent_at = None;
        if outcome == CommandOutcome::NoAnswer && self.attempts <= self.config.retries {
            self.events.push_back(SetupEvent::Resending {
                command: command.clone(),
                attempt: self.attempts,
            });
            self.pending.push_front(command);
            return;
        }
        self.attempts = 0;
        self.events.push_back(match outcome {
            CommandOutcome::Accepted => SetupEvent::Accepted(command),
            CommandOutcome::Rejected(reason) => SetupEvent::Refused { command, reason },
            CommandOutcome::NoAnswer => SetupEvent::Unanswered(command),
        });
    }

    /// When [`handle_timeout`](Setup::handle_timeout) must next be called, if ever.
    pub fn poll_timeout(&self) -> Option<f64> {
        self.sent_at.map(|t| t + self.config.answer_timeout)
    }

    pub fn poll_event(&mut self) -> Option<SetupEvent> {
        self.events.pop_front()
    }

    /// A command is out and waiting for its answer.
    pub fn is_waiting(&self) -> bool {
        self.tracker.outstanding() > 0
    }

    /// Every command has had its final answer.
    pub fn is_finished(&self) -> bool {
        self.pending.is_empty() && self.tracker.outstanding() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::command::Trigger;
    use crate::framer::Response;

    fn log(message: &str) -> Command {
        Command::Log {
            port: Some("COM1".into()),
            message: message.into(),
            trigger: Trigger::OnTime(0.1),
        }
    }

    fn commands() -> Vec<Command> {
        vec![Command::UnlogAll { port: None }, log("BESTPOSB"), log("GPGGA")]
    }

    fn config(dialect: Dialect) -> SetupConfig {
        SetupConfig {
            dialect,
            answer_timeout: 1.0,
            retries: 2,
        }
    }

    fn events(s: &mut Setup) -> Vec<SetupEvent> {
        std::iter::from_fn(|| s.poll_event()).collect()
    }

    const OK: Message = Message::Response(Response::Ok, None);

    #[test]
    fn commands_go_out_one_at_a_time_each_after_the_previous_answer() {
        let mut s = Setup::new(commands(), config(Dialect::Oem4));
        assert_eq!(s.poll_transmit(0.0).as_deref(), Some("UNLOGALL\r\n"));
        assert_eq!(s.poll_transmit(0.1), None, "one at a time");
        assert_eq!(s.poll_timeout(), Some(1.0));
        s.handle_message(&OK, 0.2);
        assert_eq!(events(&mut s), [SetupEvent::Accepted(Command::UnlogAll { port: None })]);
        assert_eq!(s.poll_timeout(), None);
        assert_eq!(
            s.poll_transmit(0.2).as_deref(),
            Some("LOG COM1 BESTPOSB ONTIME 0.1\r\n")
        );
        // Logs and prompts are no answers in the OEM4 dialect.
        s.handle_message(&Message::Prompt("COM1".into()), 0.3);
        assert!(s.is_waiting());
        let refusal = Message::Response(Response::Error("Invalid Message. Field = 2".into()), None);
        s.handle_message(&refusal, 0.4);
        assert_eq!(
            events(&mut s),
            [SetupEvent::Refused {
                command: log("BESTPOSB"),
                reason: "Invalid Message. Field = 2".into()
            }]
        );
        assert!(!s.is_finished(), "a refusal does not stop the set-up");
        assert_eq!(s.poll_transmit(0.4).as_deref(), Some("LOG COM1 GPGGA ONTIME 0.1\r\n"));
        s.handle_message(&OK, 0.5);
        assert_eq!(events(&mut s), [SetupEvent::Accepted(log("GPGGA"))]);
        assert!(s.is_finished());
        assert_eq!(s.poll_transmit(0.6), None);
    }

    #[test]
    fn an_unanswered_command_is_sent_again_then_counted_unanswered_and_the_rest_goes_on() {
        let mut s = Setup::new(commands(), config(Dialect::Oem4));
        assert!(s.poll_transmit(0.0).is_some());
        s.handle_timeout(0.99);
        assert_eq!(events(&mut s), []);
        let unlog = Command::UnlogAll { port: None };
        for (attempt, at) in [(1, 1.0), (2, 2.0)] {
            s.handle_timeout(at);
            assert_eq!(
                events(&mut s),
                [SetupEvent::Resending {
                    command: unlog.clone(),
                    attempt
                }]
            );
            assert_eq!(s.poll_transmit(at).as_deref(), Some("UNLOGALL\r\n"));
            assert_eq!(s.poll_timeout(), Some(at + 1.0));
        }
        s.handle_timeout(3.0);
        assert_eq!(events(&mut s), [SetupEvent::Unanswered(unlog)]);
        assert_eq!(
            s.poll_transmit(3.0).as_deref(),
            Some("LOG COM1 BESTPOSB ONTIME 0.1\r\n")
        );
        // The attempts start again for the next command: an answer on its second attempt is accepted.
        s.handle_timeout(4.0);
        assert!(matches!(events(&mut s)[..], [SetupEvent::Resending { attempt: 1, .. }]));
        assert!(s.poll_transmit(4.0).is_some());
        s.handle_message(&OK, 4.5);
        assert_eq!(events(&mut s), [SetupEvent::Accepted(log("BESTPOSB"))]);
    }

    #[test]
    fn an_oem3_receiver_answers_with_its_prompt_in_lower_case() {
        let mut s = Setup::new(vec![log("POSB")], config(Dialect::Oem3));
        assert_eq!(s.poll_transmit(0.0).as_deref(), Some("log com1 posb ontime 0.1\r\n"));
        s.handle_message(&Message::Prompt("Com1".into()), 0.1);
        assert_eq!(events(&mut s), [SetupEvent::Accepted(log("POSB"))]);
        assert!(s.is_finished());
    }

    #[test]
    fn no_commands_is_finished_from_the_start() {
        let mut s = Setup::new(Vec::new(), config(Dialect::Oem4));
        assert!(s.is_finished());
        assert_eq!(s.poll_transmit(0.0), None);
        assert_eq!(s.poll_timeout(), None);
    }
}
