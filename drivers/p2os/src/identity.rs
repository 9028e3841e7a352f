//! The robot's answer to SYNC2 (packet type 0x02): its name, class and subclass as three NUL-terminated strings.
//!
//! Clients pick the model's conversion factors from the subclass (see [`crate::model`]).

use crate::packet::{encode_frame, EncodeError, Frame};
use crate::wire::{write_c_string, Reader};

/// Packet type of the SYNC2 reply.
pub const IDENTITY_TYPE: u8 = 0x02;

/// Who the robot says it is.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Identity {
    /// The robot's FLASH-stored name.
    pub name: String,
    /// Robot class, typically `Pioneer`.
    pub class: String,
    /// Model, for example `p2at` or `pionat` (case varies between firmwares).
    pub subclass: String,
}

/// A SYNC2 reply that cannot be read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum IdentityError {
    #[error("packet type 0x{0:02X} is not a SYNC2 reply")]
    WrongType(u8),
    #[error("SYNC2 reply has {0} of the three strings")]
    Missing(usize),
}

impl Identity {
    pub fn new(name: impl Into<String>, class: impl Into<String>, subclass: impl Into<String>) -> Self {
        Identity {
            name: name.into(),
            class: class.into(),
            subclass: subclass.into(),
        }
    }

    /// Reads the reply; the last string may lack its NUL (the frame's end terminates it).
    pub fn decode(frame: &Frame) -> Result<Identity, IdentityError> {
        if frame.kind != IDENTITY_TYPE {
            return Err(IdentityError::WrongType(frame.kind));
        }
        let mut r = Reader::new(&frame.payload);
        let name = r.c_string().ok_or(IdentityError::Missing(0))?;
        let class = r.c_string().ok_or(IdentityError::Missing(1))?;
        let subclass = match r.c_string() {
            Some(s) => s,
            None if r.remaining() > 0 => String::from_utf8_lossy(r.rest()).into_owned(),
            None => return Err(IdentityError::Missing(2)),
        };
        Ok(Identity { name, class, subclass })
    }

    /// The reply on the wire.
    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        let mut payload = Vec::new();
        for s in [&self.name, &self.class, &self.subclass] {
            write_c_string(s, &mut payload)?;
        }
        encode_frame(IDENTITY_TYPE, &payload)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::packet::Decoder;

    #[test]
    fn the_captured_amrisim_reply() {
        let mut bytes = vec![0xFA, 0xFB, 0x18, 0x02];
        bytes.extend_from_slice(b"AMRISim\0Pioneer\0p2at\0");
        bytes.extend_from_slice(&[0xE6, 0xBA]);
        let mut d = Decoder::new();
        d.push(&bytes);
        let id = Identity::decode(&d.next_frame().expect("checksum matches the capture")).unwrap();
        assert_eq!(id, Identity::new("AMRISim", "Pioneer", "p2at"));
        assert_eq!(id.encode().unwrap(), bytes);
    }

    #[test]
    fn tolerates_a_missing_last_nul_and_rejects_missing_strings() {
        let frame = Frame::new(IDENTITY_TYPE, b"r\0Pioneer\0pionat".to_vec());
        assert_eq!(Identity::decode(&frame).unwrap().subclass, "pionat");
        assert_eq!(
            Identity::decode(&Frame::new(IDENTITY_TYPE, b"r\0Pioneer\0".to_vec())),
            Err(IdentityError::Missing(2))
        );
        assert_eq!(
            Identity::decode(&Frame::new(IDENTITY_TYPE, b"r".to_vec())),
            Err(IdentityError::Missing(0))
        );
        assert_eq!(
            Identity::decode(&Frame::new(0x32, vec![])),
            Err(IdentityError::WrongType(0x32))
        );
        assert_eq!(Identity::new("a\0b", "c", "d").encode(), Err(EncodeError::NulInString));
    }
}
