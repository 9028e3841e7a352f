//! Any bytes as one request line: the parser answers with a request or an error, never a panic, and a `?MARK` it
//! accepts carries a label the landmark store takes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use locd::landmarks::MAX_LABEL_LEN;
use locd::protocol::request::{looks_like_http, parse_request, Request};

fuzz_target!(|line: &[u8]| {
    let _ = looks_like_http(line);
    if let Ok(Request::Mark(mark)) = parse_request(line) {
        let chars = mark.label.chars().count();
        assert!((1..=MAX_LABEL_LEN).contains(&chars), "label of {chars} characters: {:?}", mark.label);
        assert_eq!(mark.label.trim(), mark.label, "label not trimmed");
        assert!(
            locd::landmarks::validate_label(&mark.label).is_ok(),
            "the parser took a label the store refuses: {:?}",
            mark.label
        );
    }
});
