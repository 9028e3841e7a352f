//! Nothing but tests: `tests/nmea_reference.rs` checks novatel's NMEA decoding against the `nmea` crate.
