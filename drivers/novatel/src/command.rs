//! Receiver set-up commands, both generations: encoding for the host, parsing for the emulator, and matching the
//! receiver's answers to the commands sent so a caller knows whether each one was accepted.
//!
//! Commands go out as abbreviated ASCII text lines (`LOG COM1 BESTPOSB ONTIME 0.1`), which every OEM4+ receiver
//! answers with `<OK` or `<ERROR:reason` in order. OEM3 receivers take lower-case commands (`log com1 posb ontime
//! 0.1`) and answer with their `Com1>` prompt (an error adds a text line first).

use crate::framer::Response;
use crate::message::Message;
use std::collections::VecDeque;

/// Which receiver generation's command dialect to speak.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Dialect {
    /// OEM4, OEMV, OEM6, OEM7.
    #[default]
    Oem4,
    /// MiLLennium / GPSCard (the 3111RE).
    Oem3,
}

/// When a log is produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Trigger {
    /// Every `period` seconds.
    OnTime(f64),
    OnNew,
    OnChanged,
    Once,
}

/// A set-up command.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// Stop every log on `port` (the port the command arrives on when None).
    UnlogAll { port: Option<String> },
    /// Start a log: `message` is the full name with its format suffix (`BESTPOSB`, `BESTPOSA`, `GPGGA`, `POSB`).
    Log {
        port: Option<String>,
        message: String,
        trigger: Trigger,
    },
    /// Stop one log.
    Unlog { port: Option<String>, message: String },
}

impl Command {
    /// The command line, with CR LF, in the given dialect.
    pub fn encode(&self, dialect: Dialect) -> String {
        let mut words: Vec<String> = Vec::new();
        match self {
            Command::UnlogAll { port } => {
                words.push("UNLOGALL".into());
                words.extend(port.clone());
            }
            Command::Log { port, message, trigger } => {
                words.push("LOG".into());
                words.extend(port.clone());
                words.push(message.clone());
                match trigger {
                    Trigger::OnTime(p) => {
                        words.push("ONTIME".into());
                        words.push(format_period(*p));
                    }
                    Trigger::OnNew => words.push("ONNEW".into()),
                    Trigger::OnChanged => words.push("ONCHANGED".into()),
                    Trigger::Once => words.push("ONCE".into()),
                }
            }
            Command::Unlog { port, message } => {
                words.push("UNLOG".into());
                words.extend(port.clone());
                words.push(message.clone());
            }
        }
        let line = words.join(" ");
        match dialect {
            Dialect::Oem4 => format!("{line}\r\n"),
            Dialect::Oem3 => format!("{}\r\n", line.to_ascii_lowercase()),
        }
    }

    /// Parse a command line as a receiver does: any case, words separated by spaces or commas, a port optional.
    pub fn parse(line: &str) -> Result<Command, String> {
        let words: Vec<String> = line
            .split([' ', ',', '\t'])
            .filter(|w| !w.is_empty())
            .map(|w| w.to_ascii_uppercase())
            .collect();
        let is_port = |w: &str| {
            ["COM", "USB", "ICOM", "NCOM", "THISPORT", "ALLPORTS", "FILE"]
                .iter()
                .any(|p| w.starts_with(p))
        };
        let Some(verb) = words.first() else {
            return Err("empty command".into());
        };
        let mut rest = words[1..].iter().map(String::as_str).peekable();
        let port = rest.next_if(|w| is_port(w)).map(str::to_string);
        match verb.as_str() {
            "UNLOGALL" => {
                // An optional "held" flag may follow.
                if rest.clone().count() > 1 {
                    return Err("Too many parameters".into());
                }
                Ok(Command::UnlogAll { port })
            }
            "UNLOG" => {
                let message = rest.next().ok_or("Missing parameters")?.to_string();
                Ok(Command::Unlog { port, message })
            }
            "LOG" => {
                let message = rest.next().ok_or("Missing parameters")?.to_string();
                let trigger = match rest.next() {
                    None | Some("ONCE") => Trigger::Once,
                    Some("ONNEW") => Trigger::OnNew,
                    Some("ONCHANGED") => Trigger::OnChanged,
                    Some("ONTIME") => {
                        let p: f64 = rest
                            .next()
                            .ok_or("Missing parameters")?
                            .parse()
                            .map_err(|_| "Invalid parameter".to_string())?;
                        if !(p.is_finite() && p > 0.0) {
                            return Err("Parameter 4 out of range".into());
                        }
                        Trigger::OnTime(p)
                    }
                    Some(other) => return Err(format!("Invalid trigger {other}")),
                };
                Ok(Command::Log { port, message, trigger })
            }
            _ => Err("Invalid Command Name".into()),
        }
    }
}

fn format_period(p: f64) -> String {
    let s = format!("{p:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// What became of a command.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CommandOutcome {
    Accepted,
    /// The receiver's reason, e.g. `Message is invalid for this model`.
    Rejected(String),
    /// No answer within the tracker's timeout.
    NoAnswer,
}

/// Matches answers to commands in the order they were sent. Sans-IO: times are the caller's clock in seconds.
#[derive(Debug)]
pub struct CommandTracker {
    dialect: Dialect,
    timeout: f64,
    pending: VecDeque<(Command, f64)>,
    /// OEM3: text seen since the last prompt (an error message before the prompt).
    oem3_text: Option<String>,
}

impl CommandTracker {
    /// A new instance.
    pub fn new(dialect: Dialect, timeout: f64) -> Self {
        CommandTracker {
            dialect,
            timeout,
            pending: VecDeque::new(),
            oem3_text: None,
        }
    }

    /// Record that `command` was written at `t`.
    pub fn sent(&mut self, command: Command, t: f64) {
        self.pending.push_back((command, t));
    }

    /// Commands still waiting for an answer.
    pub fn outstanding(&self) -> usize {
        self.pending.len()
    }

    /// Feed every decoded message; returns the command it answers, if it is an answer.
    pub fn on_message(&mut self, message: &Message) -> Option<(Command, CommandOutcome)> {
        let outcome = match (self.dialect, message) {
            (_, Message::Response(Response::Ok, _)) => CommandOutcome::Accepted,
            (_, Message::Response(Response::Error(e), _)) => CommandOutcome::Rejected(e.clone()),
            (Dialect::Oem3, Message::Prompt(_)) => match self.oem3_text.take() {
                Some(text) => CommandOutcome::Rejected(text),
                None => CommandOutcome::Accepted,
            },
            _ => return None,
        };
        self.pending.pop_front().map(|(c, _)| (c, outcome))
    }

    /// Text that is not a frame, between an OEM3 command and its prompt (its error message).
    pub fn on_oem3_text(&mut self, text: &str) {
        if self.dialect == Dialect::Oem3 && !self.pending.is_empty() {
            self.oem3_text = Some(text.to_string());
        }
    }

    /// Commands that have waited longer than the timeout at `now`.
    pub fn expire(&mut self, now: f64) -> Vec<(Command, CommandOutcome)> {
        let mut out = Vec::new();
        while let Some((_, t)) = self.pending.front() {
            if now - t < self.timeout {
                break;
            }
            if let Some((c, _)) = self.pending.pop_front() {
                out.push((c, CommandOutcome::NoAnswer));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log(msg: &str, p: f64) -> Command {
        Command::Log {
            port: Some("COM1".into()),
            message: msg.into(),
            trigger: Trigger::OnTime(p),
        }
    }

    #[test]
    fn encodes_both_dialects() {
        assert_eq!(
            log("BESTPOSB", 0.1).encode(Dialect::Oem4),
            "LOG COM1 BESTPOSB ONTIME 0.1\r\n"
        );
        assert_eq!(log("POSB", 1.0).encode(Dialect::Oem3), "log com1 posb ontime 1\r\n");
        assert_eq!(Command::UnlogAll { port: None }.encode(Dialect::Oem4), "UNLOGALL\r\n");
    }

    #[test]
    fn parses_what_it_encodes_and_oem3_commas() {
        let c = log("BESTPOSB", 0.05);
        assert_eq!(Command::parse(c.encode(Dialect::Oem4).trim()).unwrap(), c);
        assert_eq!(Command::parse("log com1,posa,ontime,0.5").unwrap(), log("POSA", 0.5));
        assert!(Command::parse("frobnicate").is_err());
        assert!(Command::parse("LOG COM1 BESTPOSB ONTIME -1").is_err());
    }

    #[test]
    fn responses_match_commands_in_order() {
        let mut t = CommandTracker::new(Dialect::Oem4, 1.0);
        t.sent(Command::UnlogAll { port: None }, 0.0);
        t.sent(log("BESTGPSB", 0.1), 0.0);
        t.sent(log("BESTPOSB", 0.1), 0.0);
        let ok = Message::Response(Response::Ok, None);
        let err = Message::Response(Response::Error("Invalid Message. Field = BESTGPSB".into()), None);
        assert_eq!(t.on_message(&ok).unwrap().1, CommandOutcome::Accepted);
        let (c, o) = t.on_message(&err).unwrap();
        assert_eq!(c, log("BESTGPSB", 0.1));
        assert!(matches!(o, CommandOutcome::Rejected(_)));
        assert!(t.on_message(&Message::Prompt("COM1".into())).is_none());
        assert_eq!(t.expire(0.5), vec![]);
        assert_eq!(t.expire(1.5), vec![(log("BESTPOSB", 0.1), CommandOutcome::NoAnswer)]);
    }
}
