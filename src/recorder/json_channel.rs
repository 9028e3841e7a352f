//! The recording's JSON channels (docs/recording.md): the daemon's own state beside the raw bytes, one JSON object
//! per message with a JSON Schema, so Foxglove, the `mcap` CLI and the MCAP libraries can read, plot and map it.
//!
//! The recorder knows only the channel (topic and schema) and how to write a message's JSON; what a message holds is
//! decided by its owner (the daemon's poses, device status, navigation state and marks), which keeps the recorder
//! below everything it records. Messages are queued as they are and serialized on the blocking pool, with the raw
//! chunks, so the fusion task spends no time on JSON for the file.

use crate::measurement::Seconds;

/// The message encoding of every JSON channel.
pub const JSON_ENCODING: &str = "json";
/// The schema encoding of every JSON channel.
pub const JSON_SCHEMA_ENCODING: &str = "jsonschema";

/// A JSON channel: its topic and the JSON Schema of its messages.
#[derive(Debug, PartialEq, Eq)]
pub struct JsonChannel {
    pub topic: &'static str,
    /// The schema's name as tools show it (`foxglove.PoseInFrame` for the schemas Foxglove's panels know).
    pub schema_name: &'static str,
    /// The JSON Schema document.
    pub schema: &'static str,
}

/// One message for a JSON channel.
pub trait JsonMessage: Send + 'static {
    fn channel(&self) -> &'static JsonChannel;
    /// Daemon-clock time of what the message describes, seconds (the MCAP log time).
    fn t(&self) -> Seconds;
    /// Appends the message's JSON object to `out`.
    fn write_json(&self, out: &mut Vec<u8>) -> Result<(), serde_json::Error>;
}
