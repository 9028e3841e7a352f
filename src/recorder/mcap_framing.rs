//! The record framing of an MCAP file (an opcode byte, a little-endian u64 length, the body), checked before the
//! mcap crate reads the file. The crate adds a record's declared length to its 9-byte header unchecked, so a length
//! near `u64::MAX` panics (an overflow) where it should be refused (found by the `recording` fuzz target): the
//! reader is only ever given records that lie inside the file, and chunks whose records lie inside the chunk.

/// Opcodes of the records whose framing matters here (the MCAP specification's numbers).
const OP_FOOTER: u8 = 0x02;
const OP_CHUNK: u8 = 0x06;
/// Opcode and length.
const HEADER: usize = 9;

/// What the framing of a file shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Framing {
    /// Every record lies inside the file (up to the footer, after which only the end magic follows).
    Whole,
    /// The record starting at this byte runs past the end of the file: everything before it is whole.
    Cut { at: usize },
    /// The chunk starting at this byte holds a record that runs past the chunk's end.
    BadChunk { at: usize },
}

/// The `N` bytes at `at`, if `file` has them.
fn field<const N: usize>(file: &[u8], at: usize) -> Option<[u8; N]> {
    file.get(at..at.checked_add(N)?)?.try_into().ok()
}

/// The body of the record at `at` in `data`, if its header and body lie inside `data`.
fn record(data: &[u8], at: usize) -> Option<(u8, &[u8])> {
    let [opcode] = field::<1>(data, at)?;
    let len = usize::try_from(u64::from_le_bytes(field(data, at + 1)?)).ok()?;
    let start = at + HEADER;
    Some((opcode, data.get(start..start.checked_add(len)?)?))
}

/// Whether an uncompressed chunk's records lie inside it (a compressed one is the crate's to refuse).
fn chunk_records_fit(body: &[u8]) -> bool {
    // Start and end time, uncompressed size, uncompressed CRC, then the compression's name and the records.
    let name_at = 8 + 8 + 8 + 4;
    let Some(name_len) = field::<4>(body, name_at).and_then(|n| usize::try_from(u32::from_le_bytes(n)).ok()) else {
        return false;
    };
    let Some(records_at) = (name_at + 4).checked_add(name_len) else {
        return false;
    };
    if name_len != 0 {
        return true;
    }
    let Some(records_len) = field::<8>(body, records_at).and_then(|n| usize::try_from(u64::from_le_bytes(n)).ok())
    else {
        return false;
    };
    let Some(records) = body.get(records_at + 8..).and_then(|r| r.get(..records_len)) else {
        return false;
    };
    let mut at = 0;
    while at < records.len() {
        match record(records, at) {
            Some((_, inner)) => at += HEADER + inner.len(),
            None => return false,
        }
    }
    true
}

/// Walks `file`'s records from just after the leading magic.
pub fn check(file: &[u8]) -> Framing {
    let mut at = mcap::MAGIC.len().min(file.len());
    while at < file.len() {
        let Some((opcode, body)) = record(file, at) else {
            return Framing::Cut { at };
        };
        if opcode == OP_FOOTER {
            return Framing::Whole;
        }
        if opcode == OP_CHUNK && !chunk_records_fit(body) {
            return Framing::BadChunk { at };
        }
        at += HEADER + body.len();
    }
    Framing::Whole
}

/// Where the first record that runs past the end of `file` starts; the end of the file if none does.
pub fn first_cut_record(file: &[u8]) -> u64 {
    match check(file) {
        Framing::Cut { at } => at as u64,
        Framing::Whole | Framing::BadChunk { .. } => file.len() as u64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(opcode: u8, len: u64) -> Vec<u8> {
        let mut h = vec![opcode];
        h.extend_from_slice(&len.to_le_bytes());
        h
    }

    #[test]
    fn cut_records_and_lengths_past_the_end_are_found() {
        let mut file = mcap::MAGIC.to_vec();
        file.extend(header(0x01, 3));
        file.extend(b"abc");
        assert_eq!(check(&file), Framing::Whole);
        let whole = file.len();
        file.extend(header(0x05, u64::MAX - 3));
        assert_eq!(check(&file), Framing::Cut { at: whole });
        file.truncate(whole + 4);
        assert_eq!(check(&file), Framing::Cut { at: whole }, "a header cut short");
    }

    #[test]
    fn a_chunk_whose_record_overruns_it_is_bad_and_the_footer_ends_the_walk() {
        let inner = header(0x05, u64::MAX - 3);
        let mut body = vec![0u8; 28];
        body.extend(0u32.to_le_bytes());
        body.extend((inner.len() as u64).to_le_bytes());
        body.extend(&inner);
        let mut file = mcap::MAGIC.to_vec();
        file.extend(header(OP_CHUNK, body.len() as u64));
        file.extend(&body);
        assert_eq!(check(&file), Framing::BadChunk { at: 8 });

        let mut finished = mcap::MAGIC.to_vec();
        finished.extend(header(OP_FOOTER, 0));
        finished.extend(mcap::MAGIC);
        assert_eq!(check(&finished), Framing::Whole, "the end magic is not a record");
    }
}
