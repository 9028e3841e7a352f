//! Sans-IO codec and state machines for the P2OS robot-server protocol of Pioneer robots.
//!
//! Bytes in, typed packets and events out; time is passed in as a [`Time`] and nothing here reads a clock or does
//! I/O. The same crate serves both ends: the client (the daemon's driver, [`client`]) and the robot (emulators,
//! [`robot`]).
//!
//! - [`packet`]: framing and the resynchronising [`packet::Decoder`]; [`checksum`].
//! - [`command`]: client commands, both directions.
//! - [`sip`], [`config_packet`], [`encoder_packet`], [`gyropac`], [`identity`]: robot packets, both directions.
//! - [`model`] and [`odometry`]: per-model conversion factors and ARIA-style odometry unwrapping.
//! - [`client`] and [`robot`]: the two sides of a session as state machines.

pub mod checksum;
pub mod client;
pub mod command;
pub mod config_packet;
pub mod encoder_packet;
pub mod gyropac;
pub mod identity;
pub mod model;
pub mod odometry;
pub mod packet;
pub mod robot;
pub mod sip;
mod wire;

/// A point in time: the time elapsed since an epoch of the caller's choosing (for the daemon, its start).
pub type Time = std::time::Duration;

pub use client::{Client, ClientConfig, ClientEvent, ClientState};
pub use command::{Arg, Command, CommandError, CommandPhase, EncoderMode, RawCommand};
pub use config_packet::ConfigPacket;
pub use encoder_packet::EncoderPacket;
pub use gyropac::{GyroPacket, GyroReading};
pub use identity::Identity;
pub use model::{ModelOverrides, ModelParams, SonarPose};
pub use odometry::{Odometry, OdometryPose};
pub use packet::{encode_frame, Decoder, DecoderStats, EncodeError, Frame};
pub use robot::{RobotEvent, RobotSession, RobotState};
pub use sip::{SipTail, SonarReading, StandardSip};
