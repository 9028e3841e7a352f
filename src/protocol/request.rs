//! Parsing one request line: `?NAME;` or `?NAME={json}` (a trailing `;`, CR or LF is ignored, as gpsd does).

use super::MAX_REQUEST_LEN;
use serde::Deserialize;

/// A request a client may send.
#[derive(Clone, Debug, PartialEq)]
pub enum Request {
    /// `?VERSION;`
    Version,
    /// `?POSE;` (also `?POLL;`, gpsd's name for a one-shot fix)
    Pose,
    /// `?WATCH;` reports the current watch state; `?WATCH={...}` changes it.
    Watch(Option<WatchRequest>),
    /// `?STATUS;`
    Status,
    /// `?DEVICES;`
    Devices,
    /// `?MARK={"label":"..."}`
    Mark(MarkRequest),
    /// `?MARKS;`
    Marks,
    /// `?GOTO={...}`: drive to one waypoint (authorised clients only)
    Goto(super::nav::GotoRequest),
    /// `?ROUTE={"waypoints":[...]}` (authorised clients only)
    Route(super::nav::RouteRequest),
    /// `?STOP;`: stop the route in progress (authorised clients only)
    Stop,
    /// `?NAV;`: the navigator's status
    Nav,
}

impl Request {
    /// Whether the request moves the robot, or stops it, and so needs authorisation.
    pub fn is_motion(&self) -> bool {
        matches!(self, Request::Goto(_) | Request::Route(_) | Request::Stop)
    }
}

/// The argument of `?WATCH=`. Fields gpsd clients send that locd does not use (`nmea`, `raw`, `scaled`, `timing`,
/// `split24`, `pps`, `device`) are accepted and ignored, so stock gpsd clients work unchanged.
#[derive(Clone, Debug, PartialEq, Deserialize, Default)]
pub struct WatchRequest {
    /// Start (true, the default) or stop (false) streaming.
    #[serde(default)]
    pub enable: Option<bool>,
    /// Stream POSE objects.
    #[serde(default)]
    pub pose: Option<bool>,
    /// Stream gpsd TPV objects (what gpsd clients ask for).
    #[serde(default)]
    pub json: Option<bool>,
    /// At most this many objects per second (0.1 to 1000).
    #[serde(default)]
    pub rate: Option<f64>,
    /// Stream the navigator's NAV objects: its status on every change and its events as they happen.
    #[serde(default)]
    pub nav: Option<bool>,
    /// Which poses bear a TPV: one per receiver epoch, as gpsd sends (the default), or every pose.
    #[serde(default)]
    pub tpv: Option<TpvEvery>,
}

/// The `tpv` option of `?WATCH=`: which poses a TPV stream reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TpvEvery {
    /// One TPV per receiver epoch (once a second of dead reckoning without one): gpsd's cadence.
    #[default]
    Epoch,
    /// A TPV with every pose update (100 Hz and more with the gyro).
    Pose,
}

/// What `?WATCH` leaves a connection streaming.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct WatchState {
    pub pose: bool,
    pub tpv: bool,
    /// Objects per second at most; `None` is every update.
    pub rate: Option<f64>,
    /// Which poses bear a TPV.
    pub tpv_every: TpvEvery,
    /// NAV status and events.
    pub nav: bool,
}

impl WatchState {
    /// Whether anything streams.
    pub fn enabled(&self) -> bool {
        self.streams_pose() || self.nav
    }

    /// Whether the pose streams, as POSE, TPV or both.
    pub fn streams_pose(&self) -> bool {
        self.pose || self.tpv
    }

    /// The state after `request`, starting from `self`.
    ///
    /// `enable:false` stops everything. `enable:true` streams POSE unless the client asked only for gpsd's `json`
    /// (then TPV only, which is what gpsd clients expect); `pose` and `json` can be combined explicitly. A request
    /// that names `nav` and neither `pose` nor `json` changes only the NAV stream.
    pub fn apply(&self, request: &WatchRequest) -> WatchState {
        if request.enable == Some(false) {
            return WatchState::default();
        }
        let rate = request.rate.or(self.rate);
        if request.nav.is_some() && request.pose.is_none() && request.json.is_none() {
            return WatchState {
                nav: request.nav == Some(true),
                rate,
                ..*self
            };
        }
        let tpv = request.json.unwrap_or(self.tpv && request.pose.is_none());
        let pose = request.pose.unwrap_or(!tpv || (self.pose && request.json.is_none()));
        WatchState {
            pose,
            tpv,
            rate,
            nav: request.nav.unwrap_or(self.nav),
            tpv_every: request.tpv.unwrap_or(self.tpv_every),
        }
    }
}

/// The argument of `?MARK=`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkRequest {
    pub label: String,
}

impl Request {
    /// The request changes the daemon's state (beyond the asking connection's own streaming options), so it is
    /// refused where anyone on the machine can connect (the TCP listener).
    pub fn changes_state(&self) -> bool {
        match self {
            Request::Mark(_) | Request::Goto(_) | Request::Route(_) | Request::Stop => true,
            Request::Nav
            | Request::Version
            | Request::Pose
            | Request::Watch(_)
            | Request::Status
            | Request::Devices
            | Request::Marks => false,
        }
    }
}

/// Whether `line` (a connection's first) is the start of an HTTP request: a request line (`POST / HTTP/1.1`) or a
/// header (`Host: ...`). A web page can make a browser send one to a loopback port, so such a connection is closed
/// without anything in it being acted on.
pub fn looks_like_http(line: &[u8]) -> bool {
    const METHODS: [&[u8]; 9] = [
        b"GET ",
        b"POST ",
        b"PUT ",
        b"HEAD ",
        b"DELETE ",
        b"OPTIONS ",
        b"PATCH ",
        b"CONNECT ",
        b"TRACE ",
    ];
    let line = line.trim_ascii();
    let header = line
        .iter()
        .position(|&b| b == b':')
        .is_some_and(|colon| colon > 0 && line[..colon].iter().all(|b| b.is_ascii_alphanumeric() || *b == b'-'));
    METHODS.iter().any(|m| line.starts_with(m))
        || line.windows(6).any(|w| w == b" HTTP/")
        || header && !line.starts_with(b"?")
}

/// Why a request line was refused. The message goes back to the client in an ERROR object.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RequestError {
    #[error("request longer than {MAX_REQUEST_LEN} bytes")]
    TooLong,
    #[error("binary data in request (requests are printable ASCII lines)")]
    Binary,
    #[error("requests start with '?', as in ?POSE;")]
    NoQuestionMark,
    #[error("empty request name")]
    NoName,
    #[error("unknown request ?{0}")]
    Unknown(String),
    #[error("?{name} takes no argument")]
    UnexpectedArgument { name: &'static str },
    #[error("?{name} needs an argument: ?{name}={{...}}")]
    MissingArgument { name: &'static str },
    #[error("malformed ?{name} argument: {message}")]
    BadArgument { name: &'static str, message: String },
}

/// Parses one line (without or with its line ending).
pub fn parse_request(line: &[u8]) -> Result<Request, RequestError> {
    if line.len() > MAX_REQUEST_LEN + 2 {
        return Err(RequestError::TooLong);
    }
    let line = trim_line_end(line);
    if line.len() > MAX_REQUEST_LEN {
        return Err(RequestError::TooLong);
    }
    // Printable ASCII plus tab and space; JSON strings may carry other characters as \u escapes.
    if line.iter().any(|&b| !(b == b'\t' || (0x20..0x7f).contains(&b))) {
        return Err(RequestError::Binary);
    }
    // Checked above: every byte is ASCII.
    let text = std::str::from_utf8(line).map_err(|_| RequestError::Binary)?.trim();
    let text = text.strip_suffix(';').unwrap_or(text);
    let body = text.strip_prefix('?').ok_or(RequestError::NoQuestionMark)?;
    let (name, argument) = match body.split_once('=') {
        Some((name, arg)) => (name, Some(arg)),
        None => (body, None),
    };
    if name.is_empty() {
        return Err(RequestError::NoName);
    }
    match name.to_ascii_uppercase().as_str() {
        "VERSION" => no_argument("VERSION", argument).map(|_| Request::Version),
        "POSE" | "POLL" => no_argument("POSE", argument).map(|_| Request::Pose),
        "STATUS" => no_argument("STATUS", argument).map(|_| Request::Status),
        "DEVICES" => no_argument("DEVICES", argument).map(|_| Request::Devices),
        "MARKS" => no_argument("MARKS", argument).map(|_| Request::Marks),
        "STOP" => no_argument("STOP", argument).map(|_| Request::Stop),
        "NAV" => no_argument("NAV", argument).map(|_| Request::Nav),
        "GOTO" => {
            let arg = argument.ok_or(RequestError::MissingArgument { name: "GOTO" })?;
            json_argument("GOTO", arg).map(Request::Goto)
        }
        "ROUTE" => {
            let arg = argument.ok_or(RequestError::MissingArgument { name: "ROUTE" })?;
            json_argument("ROUTE", arg).map(Request::Route)
        }
        "WATCH" => match argument {
            None => Ok(Request::Watch(None)),
            Some(arg) => {
                let watch: WatchRequest = json_argument("WATCH", arg)?;
                if let Some(rate) = watch.rate {
                    if !(0.1..=1000.0).contains(&rate) {
                        return Err(RequestError::BadArgument {
                            name: "WATCH",
                            message: format!("rate {rate} is outside 0.1 to 1000 per second"),
                        });
                    }
                }
                Ok(Request::Watch(Some(watch)))
            }
        },
        "MARK" => {
            let arg = argument.ok_or(RequestError::MissingArgument { name: "MARK" })?;
            let mark: MarkRequest = json_argument("MARK", arg)?;
            let label = mark.label.trim();
            crate::landmarks::validate_label(label).map_err(|e| RequestError::BadArgument {
                name: "MARK",
                message: e.to_string(),
            })?;
            Ok(Request::Mark(MarkRequest {
                label: label.to_string(),
            }))
        }
        _ => Err(RequestError::Unknown(name.chars().take(32).collect())),
    }
}

fn trim_line_end(mut line: &[u8]) -> &[u8] {
    while let [rest @ .., b'\n' | b'\r'] = line {
        line = rest;
    }
    line
}

fn no_argument(name: &'static str, argument: Option<&str>) -> Result<(), RequestError> {
    match argument {
        None => Ok(()),
        Some(_) => Err(RequestError::UnexpectedArgument { name }),
    }
}

fn json_argument<T: for<'de> Deserialize<'de>>(name: &'static str, arg: &str) -> Result<T, RequestError> {
    if arg.trim().is_empty() {
        return Err(RequestError::MissingArgument { name });
    }
    serde_json::from_str(arg).map_err(|e| RequestError::BadArgument {
        name,
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn simple_requests_with_any_terminator() {
        for line in ["?POSE;", "?POSE", "?POSE;\r\n", "?pose;\n", "  ?POSE;  "] {
            assert_eq!(parse_request(line.as_bytes()), Ok(Request::Pose), "{line:?}");
        }
        assert_eq!(parse_request(b"?POLL;"), Ok(Request::Pose));
        assert_eq!(parse_request(b"?STATUS;"), Ok(Request::Status));
        assert_eq!(parse_request(b"?DEVICES;"), Ok(Request::Devices));
        assert_eq!(parse_request(b"?MARKS;"), Ok(Request::Marks));
        assert_eq!(parse_request(b"?VERSION;"), Ok(Request::Version));
        assert_eq!(parse_request(b"?WATCH;"), Ok(Request::Watch(None)));
    }

    #[test]
    fn watch_forms() {
        let req = |s: &str| match parse_request(s.as_bytes()) {
            Ok(Request::Watch(Some(w))) => w,
            other => panic!("{s}: {other:?}"),
        };
        let off = WatchState::default();
        let native = off.apply(&req(r#"?WATCH={"enable":true,"pose":true,"rate":10}"#));
        assert_eq!(
            native,
            WatchState {
                pose: true,
                tpv: false,
                rate: Some(10.0),
                tpv_every: TpvEvery::Epoch,
                nav: false,
            }
        );
        // What gpspipe -w, cgps and the python gps module send.
        let gpsd = off.apply(&req(r#"?WATCH={"enable":true,"json":true};"#));
        assert_eq!(
            gpsd,
            WatchState {
                pose: false,
                tpv: true,
                rate: None,
                tpv_every: TpvEvery::Epoch,
                nav: false,
            }
        );
        let every_pose = off.apply(&req(r#"?WATCH={"enable":true,"json":true,"tpv":"pose"}"#));
        assert_eq!((every_pose.tpv, every_pose.tpv_every), (true, TpvEvery::Pose));
        // A later change that does not name the cadence keeps it; one that does, changes it.
        assert_eq!(every_pose.apply(&req(r#"?WATCH={"rate":5}"#)).tpv_every, TpvEvery::Pose);
        assert_eq!(
            every_pose.apply(&req(r#"?WATCH={"tpv":"epoch"}"#)).tpv_every,
            TpvEvery::Epoch
        );
        assert!(matches!(
            parse_request(br#"?WATCH={"json":true,"tpv":"sometimes"}"#),
            Err(RequestError::BadArgument { name: "WATCH", .. })
        ));
        let both = off.apply(&req(r#"?WATCH={"enable":true,"json":true,"pose":true}"#));
        assert!(both.pose && both.tpv);
        assert_eq!(native.apply(&req(r#"?WATCH={"enable":false}"#)), WatchState::default());
        assert!(off.apply(&req(r#"?WATCH={"enable":true}"#)).pose);
        // gpsd fields locd does not use are ignored.
        let extra = off.apply(&req(
            r#"?WATCH={"enable":true,"json":true,"nmea":false,"scaled":true,"device":"/dev/x"}"#,
        ));
        assert!(extra.tpv);
    }

    #[test]
    fn nav_streams_on_its_own_or_beside_the_pose() {
        let req = |s: &str| match parse_request(s.as_bytes()) {
            Ok(Request::Watch(Some(w))) => w,
            other => panic!("{s}: {other:?}"),
        };
        let off = WatchState::default();
        let nav = off.apply(&req(r#"?WATCH={"nav":true}"#));
        assert_eq!((nav.nav, nav.streams_pose(), nav.enabled()), (true, false, true));
        assert_eq!(off.apply(&req(r#"?WATCH={"enable":true,"nav":true}"#)), nav);
        // Turning NAV off leaves nothing streaming rather than starting the pose.
        assert_eq!(nav.apply(&req(r#"?WATCH={"nav":false}"#)), WatchState::default());
        let pose_and_nav = nav.apply(&req(r#"?WATCH={"pose":true}"#));
        assert!(pose_and_nav.pose && pose_and_nav.nav && !pose_and_nav.tpv);
        let tpv = off.apply(&req(r#"?WATCH={"enable":true,"json":true}"#));
        let tpv_and_nav = tpv.apply(&req(r#"?WATCH={"nav":true}"#));
        assert!(tpv_and_nav.tpv && tpv_and_nav.nav && !tpv_and_nav.pose);
        assert_eq!(tpv_and_nav.apply(&req(r#"?WATCH={"nav":false}"#)), tpv);
        let all = off.apply(&req(r#"?WATCH={"pose":true,"json":true,"nav":true}"#));
        assert!(all.pose && all.tpv && all.nav);
        assert_eq!(all.apply(&req(r#"?WATCH={"enable":false}"#)), WatchState::default());
    }

    #[test]
    fn refusals() {
        use RequestError::*;
        assert_eq!(parse_request(b"?FOO;"), Err(Unknown("FOO".into())));
        assert_eq!(parse_request(b"POSE;"), Err(NoQuestionMark));
        assert_eq!(parse_request(b"?;"), Err(NoName));
        assert_eq!(parse_request(b"?POSE={}"), Err(UnexpectedArgument { name: "POSE" }));
        assert_eq!(parse_request(b"?MARK;"), Err(MissingArgument { name: "MARK" }));
        assert!(matches!(
            parse_request(b"?WATCH={\"enable\":tru"),
            Err(BadArgument { name: "WATCH", .. })
        ));
        assert!(matches!(
            parse_request(b"?WATCH={\"rate\":0}"),
            Err(BadArgument { name: "WATCH", .. })
        ));
        assert!(matches!(
            parse_request(b"?WATCH={\"rate\":-5}"),
            Err(BadArgument { .. })
        ));
        assert!(matches!(
            parse_request(b"?MARK={\"label\":\"  \"}"),
            Err(BadArgument { name: "MARK", .. })
        ));
        assert!(matches!(
            parse_request(b"?MARK={\"label\":\"a\",\"x\":1}"),
            Err(BadArgument { .. })
        ));
        assert_eq!(parse_request(b"?PO\x00SE;"), Err(Binary));
        assert_eq!(parse_request(&[0xff, 0xfe, b'?']), Err(Binary));
        let long = format!("?MARK={{\"label\":\"{}\"}}", "a".repeat(MAX_REQUEST_LEN));
        assert_eq!(parse_request(long.as_bytes()), Err(TooLong));
    }

    /// `?MARK` with `label` as a JSON string, every character beyond ASCII escaped (requests are ASCII).
    fn mark_escaped(label: &str) -> String {
        let escaped: String = label
            .encode_utf16()
            .map(|u| match char::from_u32(u32::from(u)) {
                Some(c) if c.is_ascii() && !c.is_ascii_control() && c != '"' && c != '\\' => c.to_string(),
                _ => format!("\\u{u:04x}"),
            })
            .collect();
        format!("?MARK={{\"label\":\"{escaped}\"}}")
    }

    #[test]
    fn labels_with_invisible_or_reordering_characters_are_refused() {
        for (c, code) in [
            ('\u{202E}', "U+202E"),
            ('\u{200B}', "U+200B"),
            ('\u{FEFF}', "U+FEFF"),
            ('\u{2028}', "U+2028"),
            ('\u{2029}', "U+2029"),
            ('\u{7}', "U+0007"),
        ] {
            let request = mark_escaped(&format!("door{c}3"));
            match parse_request(request.as_bytes()) {
                Err(RequestError::BadArgument { name: "MARK", message }) => {
                    assert!(message.contains(code), "{message}")
                }
                other => panic!("{code}: {other:?}"),
            }
        }
        // Letters, marks and symbols of any script are labels.
        for label in ["Tür 3", "ドア 3", "café", "d\u{0301}oor ✓"] {
            let request = mark_escaped(label);
            assert_eq!(
                parse_request(request.as_bytes()),
                Ok(Request::Mark(MarkRequest { label: label.into() })),
                "{label}"
            );
        }
    }

    #[test]
    fn http_is_told_from_requests() {
        for line in [
            &b"POST / HTTP/1.1\r\n"[..],
            b"GET /?POSE; HTTP/1.0",
            b"Host: 127.0.0.1:2947",
            b"host:x",
            b"OPTIONS * HTTP/1.1",
            b"Content-Type: text/plain",
        ] {
            assert!(looks_like_http(line), "{}", String::from_utf8_lossy(line));
        }
        for line in [
            &b"?POSE;"[..],
            b"?MARK={\"label\":\"a: b\"}",
            b"?WATCH={\"enable\":true}",
            b"hello",
        ] {
            assert!(!looks_like_http(line), "{}", String::from_utf8_lossy(line));
        }
    }

    #[test]
    fn mark_label_is_trimmed() {
        assert_eq!(
            parse_request(br#"?MARK={"label":"  door 3 "};"#),
            Ok(Request::Mark(MarkRequest { label: "door 3".into() }))
        );
    }

    proptest! {
        #[test]
        fn no_input_panics(bytes in proptest::collection::vec(any::<u8>(), 0..1100)) {
            let _ = parse_request(&bytes);
        }

        #[test]
        fn printable_garbage_after_question_mark_never_panics(s in "\\?[ -~]{0,200}") {
            let _ = parse_request(s.as_bytes());
        }
    }
}
