//! Little-endian field reading and writing shared by the packet types, and the "optional tail" pattern.
//!
//! Several robot packets (the SIP tail, CONFIG) grew over firmware versions by appending fields, and clients read
//! each field only if the packet still has bytes for it. [`optional_fields!`] declares such a run of fields once and
//! generates the reader and writer, so the two cannot disagree about the order.

use crate::packet::EncodeError;

/// A cursor over a payload; every read either consumes a whole field or nothing.
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Self {
        Reader { buf, pos: 0 }
    }

    pub(crate) fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    pub(crate) fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let bytes: [u8; N] = self.buf.get(self.pos..self.pos + N)?.try_into().ok()?;
        self.pos += N;
        Some(bytes)
    }

    /// A NUL-terminated string; `None` (and nothing consumed) if no NUL follows.
    pub(crate) fn c_string(&mut self) -> Option<String> {
        let rest = &self.buf[self.pos..];
        let nul = rest.iter().position(|&b| b == 0)?;
        self.pos += nul + 1;
        Some(String::from_utf8_lossy(&rest[..nul]).into_owned())
    }

    /// Everything not read yet.
    pub(crate) fn rest(&mut self) -> &'a [u8] {
        let rest = &self.buf[self.pos..];
        self.pos = self.buf.len();
        rest
    }
}

/// One field of a packet as it sits on the wire (integers little-endian, strings NUL-terminated).
pub(crate) trait WireField: Sized {
    fn read(r: &mut Reader<'_>) -> Option<Self>;
    fn write(&self, out: &mut Vec<u8>) -> Result<(), EncodeError>;
}

macro_rules! int_field {
    ($($t:ty),*) => {$(
        impl WireField for $t {
            fn read(r: &mut Reader<'_>) -> Option<Self> {
                r.take().map(<$t>::from_le_bytes)
            }
            fn write(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
                out.extend_from_slice(&self.to_le_bytes());
                Ok(())
            }
        }
    )*};
}
int_field!(u8, i8, u16, i16, u32, i32);

impl WireField for String {
    fn read(r: &mut Reader<'_>) -> Option<Self> {
        r.c_string()
    }
    fn write(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        write_c_string(self, out)
    }
}

/// Writes `s` and its terminating NUL; a NUL inside `s` would end the string early on the other side, so it is an
/// error.
pub(crate) fn write_c_string(s: &str, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    if s.as_bytes().contains(&0) {
        return Err(EncodeError::NulInString);
    }
    out.extend_from_slice(s.as_bytes());
    out.push(0);
    Ok(())
}

/// Declares a struct of `Option` fields that appear on the wire in the given order, each present only if all before
/// it are, followed by `trailing` bytes this crate does not interpret.
///
/// Generated: `read_fields(&mut Reader)` (reads while whole fields remain; the rest goes to `trailing`) and
/// `write_fields(&self, &mut Vec<u8>)` (writes fields up to the first `None`, then `trailing`).
macro_rules! optional_fields {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $( $(#[doc = $doc:literal])* $field:ident : $ty:ty, )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Debug, Default, PartialEq, Eq)]
        pub struct $name {
            $( $(#[doc = $doc])* pub $field: Option<$ty>, )*
            /// Bytes after the last whole field this crate knows (a partial field or newer firmware's additions).
            pub trailing: Vec<u8>,
        }

        impl $name {
            pub(crate) fn read_fields(r: &mut $crate::wire::Reader<'_>) -> Self {
                let mut s = Self::default();
                let mut complete = true;
                $(
                    if complete {
                        s.$field = <$ty as $crate::wire::WireField>::read(r);
                        complete = s.$field.is_some();
                    }
                )*
                let _ = complete;
                s.trailing = r.rest().to_vec();
                s
            }

            pub(crate) fn write_fields(&self, out: &mut Vec<u8>) -> Result<(), $crate::packet::EncodeError> {
                let mut complete = true;
                $(
                    if complete {
                        match &self.$field {
                            Some(v) => $crate::wire::WireField::write(v, out)?,
                            None => complete = false,
                        }
                    }
                )*
                let _ = complete;
                out.extend_from_slice(&self.trailing);
                Ok(())
            }
        }
    };
}
pub(crate) use optional_fields;
