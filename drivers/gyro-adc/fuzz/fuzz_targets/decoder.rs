//! Any bytes, in any chunking, must decode without a panic, keep the buffer bounded, and give the same events as
//! the same bytes fed whole.

#![no_main]

use gyro_adc::{Decoder, MAX_FRAME_LEN, MAX_LINE_LEN};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&split_seed, bytes)) = data.split_first() else {
        return;
    };
    let mut whole = Decoder::new();
    let expected = whole.feed(bytes);

    let mut chunked = Decoder::new();
    let mut events = Vec::new();
    let step = usize::from(split_seed % 31) + 1;
    for chunk in bytes.chunks(step) {
        chunked.push(chunk, &mut events);
        assert!(chunked.buffered() <= MAX_FRAME_LEN.max(MAX_LINE_LEN + 2));
    }
    assert_eq!(events, expected);
    assert_eq!(chunked.stats(), whole.stats());
    let s = whole.stats();
    assert!(s.frames + s.replies + s.bad_lines <= bytes.len() as u64);
});
