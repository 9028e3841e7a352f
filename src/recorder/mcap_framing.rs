//! The record framing of an MCAP file (an opcode byte, a little-endian u64 length, the body), and the length-prefixed
//! fields inside each record, checked before the mcap crate reads the file. The crate trusts lengths it reads (both
//! found by the `recording` fuzz target): it adds a record's declared length to its 9-byte header unchecked, so a
//! length near `u64::MAX` panics (an overflow), and it reserves a string's declared length before reading it, so a
//! 4-byte length in a tiny record allocates 4 GiB. The reader is only ever given records that lie inside the file,
//! chunks whose records lie inside the chunk, and records whose strings, byte arrays and maps lie inside the record.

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
    /// The record starting at this byte has a field that runs past the record's end (or, for a chunk, holds such a
    /// record or one that runs past the chunk's end).
    BadRecord { at: usize },
}

/// The fields of a record's body, in order, as far as their lengths go (the MCAP specification's layouts).
#[derive(Clone, Copy)]
enum Field {
    Fixed(usize),
    /// A u32 length, then that many bytes (a string, or a schema's data).
    Bytes32,
    /// A u64 length, then that many bytes.
    Bytes64,
    /// A u32 byte length, then string-to-string entries.
    StringMap,
    /// A u32 byte length, then entries of this fixed size (integer maps, message index arrays). The crate reads
    /// entries while it is short of the byte length, so a length that is not a whole number of entries would move
    /// every later field: it is refused.
    FixedEntries(usize),
}

fn layout(opcode: u8) -> &'static [Field] {
    use Field::*;
    match opcode {
        0x01 => &[Bytes32, Bytes32],
        0x03 => &[Fixed(2), Bytes32, Bytes32, Bytes32],
        0x04 => &[Fixed(4), Bytes32, Bytes32, StringMap],
        0x05 => &[Fixed(22)],
        0x06 => &[Fixed(28), Bytes32, Bytes64],
        0x07 => &[Fixed(2), FixedEntries(16)],
        0x08 => &[Fixed(32), FixedEntries(10), Fixed(8), Bytes32, Fixed(16)],
        0x09 => &[Fixed(16), Bytes32, Bytes32, Bytes64, Fixed(4)],
        0x0A => &[Fixed(40), Bytes32, Bytes32],
        0x0B => &[Fixed(42), FixedEntries(10)],
        0x0C => &[Bytes32, StringMap],
        0x0D => &[Fixed(16), Bytes32],
        _ => &[],
    }
}

/// The end of the length-prefixed field at `at` in `body` (`width`-byte length), if it lies inside `body`.
fn prefixed(body: &[u8], at: usize, width: usize) -> Option<usize> {
    let len = match width {
        4 => u64::from(u32::from_le_bytes(field(body, at)?)),
        _ => u64::from_le_bytes(field(body, at)?),
    };
    let end = (at + width).checked_add(usize::try_from(len).ok()?)?;
    (end <= body.len()).then_some(end)
}

/// Whether every field of a record with `opcode` lies inside `body` (fields a newer writer appends are allowed).
fn fields_fit(opcode: u8, body: &[u8]) -> bool {
    let mut at = 0usize;
    for f in layout(opcode) {
        let end = match *f {
            Field::Fixed(n) => at.checked_add(n).filter(|&e| e <= body.len()),
            Field::Bytes32 => prefixed(body, at, 4),
            Field::FixedEntries(size) => prefixed(body, at, 4).filter(|&end| (end - at - 4).is_multiple_of(size)),
            Field::Bytes64 => prefixed(body, at, 8),
            Field::StringMap => prefixed(body, at, 4).filter(|&end| {
                let entries = &body[at + 4..end];
                let mut e = 0;
                while e < entries.len() {
                    match prefixed(entries, e, 4).and_then(|k| prefixed(entries, k, 4)) {
                        Some(next) => e = next,
                        None => return false,
                    }
                }
                true
            }),
        };
        let Some(end) = end else { return false };
        at = end;
    }
    true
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

/// Whether an uncompressed chunk's records, and their fields, lie inside it (a compressed one is the crate's to
/// refuse).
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
            Some((opcode, inner)) if fields_fit(opcode, inner) => at += HEADER + inner.len(),
            _ => return false,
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
        if !fields_fit(opcode, body) || (opcode == OP_CHUNK && !chunk_records_fit(body)) {
            return Framing::BadRecord { at };
        }
        at += HEADER + body.len();
    }
    Framing::Whole
}

/// Where the first record that runs past the end of `file` starts; the end of the file if none does.
pub fn first_cut_record(file: &[u8]) -> u64 {
    match check(file) {
        Framing::Cut { at } => at as u64,
        Framing::Whole | Framing::BadRecord { .. } => file.len() as u64,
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
        // A record of an opcode this reader has no layout for (user opcodes are 0x80 and up).
        file.extend(header(0x80, 3));
        file.extend(b"abc");
        assert_eq!(check(&file), Framing::Whole);
        let whole = file.len();
        file.extend(header(0x05, u64::MAX - 3));
        assert_eq!(check(&file), Framing::Cut { at: whole });
        file.truncate(whole + 4);
        assert_eq!(check(&file), Framing::Cut { at: whole }, "a header cut short");
    }

    /// Found by the `recording` fuzz target: a channel whose topic's length is 4 GiB.
    #[test]
    fn a_string_longer_than_its_record_is_bad() {
        let mut channel = vec![0u8; 4];
        channel.extend(u32::MAX.to_le_bytes());
        let mut file = mcap::MAGIC.to_vec();
        file.extend(header(0x04, channel.len() as u64));
        file.extend(&channel);
        assert_eq!(check(&file), Framing::BadRecord { at: 8 });
        // The same channel with its fields whole: topic "t", encoding "e", one metadata entry "k" = "v".
        let mut channel = vec![0u8; 4];
        for s in [b"t", b"e"] {
            channel.extend(1u32.to_le_bytes());
            channel.extend(s);
        }
        channel.extend(10u32.to_le_bytes());
        for s in [b"k", b"v"] {
            channel.extend(1u32.to_le_bytes());
            channel.extend(s);
        }
        let mut file = mcap::MAGIC.to_vec();
        file.extend(header(0x04, channel.len() as u64));
        file.extend(&channel);
        assert_eq!(check(&file), Framing::Whole);
        // A metadata entry whose value runs past the map.
        let at = file.len() - 5;
        file[at..at + 4].copy_from_slice(&2u32.to_le_bytes());
        assert_eq!(check(&file), Framing::BadRecord { at: 8 });
    }

    /// Found by the `recording` fuzz target: a chunk index whose offsets map is not a whole number of entries, so
    /// that the crate read the compression's length (3.6 GB) from inside the map.
    #[test]
    fn a_map_that_is_not_whole_entries_is_bad() {
        let mut index = vec![0u8; 32];
        index.extend(5u32.to_le_bytes());
        index.extend([0u8; 10]);
        index.extend([0u8; 8]);
        index.extend(0u32.to_le_bytes());
        index.extend([0u8; 16]);
        let mut file = mcap::MAGIC.to_vec();
        file.extend(header(0x08, index.len() as u64));
        file.extend(&index);
        assert_eq!(check(&file), Framing::BadRecord { at: 8 });
        file[8 + 9 + 32..8 + 9 + 36].copy_from_slice(&10u32.to_le_bytes());
        assert_eq!(check(&file), Framing::Whole);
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
        assert_eq!(check(&file), Framing::BadRecord { at: 8 });

        let mut finished = mcap::MAGIC.to_vec();
        finished.extend(header(OP_FOOTER, 0));
        finished.extend(mcap::MAGIC);
        assert_eq!(check(&finished), Framing::Whole, "the end magic is not a record");
    }
}
