//! Any text as a config file: the loader answers with a config or an error, never a
//! panic; a config it accepts serializes (as the emulated runs write theirs) and loads back as the same config.
#![no_main]

use libfuzzer_sys::fuzz_target;
use locd::config::Config;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let file = Path::new("fuzz.toml");
    let Ok(config) = Config::parse(text, file) else { return };
    let written = config.to_toml();
    match Config::parse(&written, file) {
        Ok(again) => assert_eq!(again, config, "written as:\n{written}"),
        Err(e) => panic!("a config that loaded does not load as written: {e}\n{written}"),
    }
});
