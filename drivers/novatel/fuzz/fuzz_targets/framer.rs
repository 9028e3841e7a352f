//! Any bytes, in any chunking, through the framer, the decoders and the fix assembler: nothing may panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The first byte picks a chunk size so the fuzzer also explores split frames.
    let Some((&chunk, bytes)) = data.split_first() else { return };
    let chunk = chunk as usize % 64 + 1;
    let mut framer = novatel::Framer::new();
    let mut fixes = novatel::FixAssembler::new();
    for (i, piece) in bytes.chunks(chunk).enumerate() {
        for frame in framer.feed(piece) {
            if let Ok(message) = novatel::decode_frame(&frame) {
                let _ = fixes.push(&message, i as f64 * 0.1);
            }
        }
    }
    let _ = framer.finish();
    let _ = fixes.finish();
});
