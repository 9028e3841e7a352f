//! Any bytes as a recording file, through the one entry `locd replay` uses (`open_recording`, which tells MCAP from
//! LOCDREC1 by the first bytes): every chunk or error comes out, never a panic, a hang or an allocation the file's
//! size does not justify.
#![no_main]

use libfuzzer_sys::fuzz_target;
use locd::recorder::{open_recording, up_to_truncation};
use std::path::PathBuf;
use std::sync::OnceLock;

/// One file per fuzzing process, rewritten for every input.
fn scratch() -> &'static PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        let dir = std::env::var_os("LOCD_FUZZ_DIR").map_or_else(std::env::temp_dir, PathBuf::from);
        dir.join(format!("locd-fuzz-recording-{}", std::process::id()))
    })
}

fuzz_target!(|data: &[u8]| {
    let path = scratch();
    std::fs::write(path, data).expect("the scratch file is writable");
    let Ok(chunks) = open_recording(path) else { return };
    let mut bytes = 0;
    for chunk in up_to_truncation(chunks).map_while(Result::ok) {
        bytes += chunk.bytes.len();
    }
    assert!(bytes <= data.len(), "{bytes} bytes of chunks from a file of {}", data.len());
});
