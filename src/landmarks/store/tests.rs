use super::*;
use crate::landmarks::MarkStore;
use crate::pose::{GlobalPose, PlanarPose, PoseSource};

fn mark(label: &str, x: f64) -> Landmark {
    Landmark {
        label: label.into(),
        t: 12.5,
        time: Some("2026-12-12T10:00:00Z".into()),
        local: PlanarPose {
            x,
            y: 2.0,
            theta: 0.1,
            cov: [0.0; 9],
        },
        global: Some(GlobalPose {
            pose: PlanarPose {
                x: x + 1.0,
                y: 3.0,
                theta: 0.2,
                cov: [1.0; 9],
            },
            lat: 34.018552,
            lon: -118.289507,
            height: None,
        }),
        source: PoseSource::Gps,
    }
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("locd-landmarks-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    d
}

fn batch(marks: &[(&str, f64)]) -> Vec<Landmark> {
    marks.iter().map(|&(label, x)| mark(label, x)).collect()
}

fn add_one(s: &mut LandmarkStore, m: Landmark) -> Result<(), LandmarkError> {
    s.add(vec![m]).pop().expect("one result per mark")
}

fn labels(s: &LandmarkStore) -> Vec<&str> {
    s.marks().iter().map(|m| m.label.as_str()).collect()
}

#[test]
fn marks_survive_a_restart_and_relabelling_replaces() {
    let dir = temp_dir("restart");
    {
        let mut s = LandmarkStore::open(&dir, 1000).unwrap();
        add_one(&mut s, mark("mine", 1.0)).unwrap();
        add_one(&mut s, mark("door", 5.0)).unwrap();
        add_one(&mut s, mark("mine", 7.0)).unwrap();
    }
    let s = LandmarkStore::open(&dir, 1000).unwrap();
    assert_eq!(s.marks(), [mark("door", 5.0), mark("mine", 7.0)]);
    assert!(!dir.join(SNAPSHOT).exists(), "adding only appends to the journal");
    assert_eq!(fs::read_to_string(dir.join(JOURNAL)).unwrap().lines().count(), 3);
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn compaction_rewrites_the_snapshot_and_empties_the_journal_keeping_the_set() {
    let dir = temp_dir("compact");
    let mut s = LandmarkStore::open(&dir, 1000).unwrap();
    for i in 0..COMPACT_AFTER - 1 {
        add_one(&mut s, mark(&format!("m{}", i % 100), i as f64)).unwrap();
    }
    assert!(!s.compact_due());
    add_one(&mut s, mark("last", -1.0)).unwrap();
    assert!(s.compact_due());
    let before = s.marks().to_vec();
    assert_eq!(before.len(), 101);
    s.compact().unwrap();
    assert!(!s.compact_due());
    assert_eq!(fs::metadata(dir.join(JOURNAL)).unwrap().len(), 0);
    assert!(!dir.join(SNAPSHOT_TMP).exists());
    // Appends after a compaction go on in the emptied journal.
    add_one(&mut s, mark("m3", 33.0)).unwrap();
    drop(s);
    let s = LandmarkStore::open(&dir, 1000).unwrap();
    let mut expected: Vec<Landmark> = before.into_iter().filter(|m| m.label != "m3").collect();
    expected.push(mark("m3", 33.0));
    assert_eq!(s.marks(), expected);
    assert_eq!(fs::read_to_string(dir.join(JOURNAL)).unwrap().lines().count(), 1);
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_crash_between_the_snapshot_rename_and_emptying_the_journal_loads_the_same_set() {
    let dir = temp_dir("crash-compact");
    let mut s = LandmarkStore::open(&dir, 1000).unwrap();
    for (label, x) in [("a", 1.0), ("b", 2.0), ("a", 3.0), ("c", 4.0), ("b", 5.0)] {
        add_one(&mut s, mark(label, x)).unwrap();
    }
    let set = s.marks().to_vec();
    assert_eq!(labels(&s), ["a", "c", "b"]);
    let journal = fs::read(dir.join(JOURNAL)).unwrap();
    s.compact().unwrap();
    drop(s);
    // The journal as it was before it was emptied, beside the new snapshot.
    fs::write(dir.join(JOURNAL), &journal).unwrap();
    assert_eq!(LandmarkStore::open(&dir, 1000).unwrap().marks(), set);
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_torn_last_line_is_dropped_and_a_corrupt_complete_line_is_an_error() {
    let dir = temp_dir("torn");
    {
        let mut s = LandmarkStore::open(&dir, 1000).unwrap();
        add_one(&mut s, mark("kept", 1.0)).unwrap();
    }
    let mut torn = fs::read(dir.join(JOURNAL)).unwrap();
    let good = torn.len() as u64;
    torn.extend_from_slice(&serde_json::to_vec(&mark("torn", 2.0)).unwrap()[..40]);
    fs::write(dir.join(JOURNAL), &torn).unwrap();
    {
        let mut s = LandmarkStore::open(&dir, 1000).unwrap();
        assert_eq!(labels(&s), ["kept"]);
        assert_eq!(
            fs::metadata(dir.join(JOURNAL)).unwrap().len(),
            good,
            "the torn tail is cut off"
        );
        add_one(&mut s, mark("after", 3.0)).unwrap();
    }
    assert_eq!(labels(&LandmarkStore::open(&dir, 1000).unwrap()), ["kept", "after"]);

    let mut corrupt = fs::read(dir.join(JOURNAL)).unwrap();
    corrupt.splice(0..0, b"{ not a mark }\n".iter().copied());
    fs::write(dir.join(JOURNAL), &corrupt).unwrap();
    let e = LandmarkStore::open(&dir, 1000).unwrap_err();
    assert!(matches!(e, LandmarkError::CorruptJournal { line: 1, .. }), "{e:?}");
    assert!(e.to_string().contains("marks.journal:1: not a mark"), "{e}");
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_full_store_refuses_new_labels_but_takes_stored_ones_again() {
    let dir = temp_dir("full");
    let mut s = LandmarkStore::open(&dir, 3).unwrap();
    // One batch: "b" twice counts once, so "c" still fits and "d" does not.
    let results = s.add(batch(&[("a", 1.0), ("b", 2.0), ("b", 3.0), ("c", 4.0), ("d", 5.0)]));
    assert!(results[..4].iter().all(Result::is_ok), "{results:?}");
    let full = results[4].as_ref().unwrap_err();
    assert!(matches!(full, LandmarkError::Full { max: 3 }));
    assert_eq!(full.to_string(), "landmark store full (3 marks)");
    assert_eq!(labels(&s), ["a", "b", "c"]);
    add_one(&mut s, mark("a", 9.0)).unwrap();
    assert!(matches!(
        add_one(&mut s, mark("e", 0.0)),
        Err(LandmarkError::Full { max: 3 })
    ));
    drop(s);
    let s = LandmarkStore::open(&dir, 3).unwrap();
    assert_eq!(labels(&s), ["b", "c", "a"]);
    assert_eq!(s.marks()[2], mark("a", 9.0));
    assert_eq!(s.marks()[0], mark("b", 3.0));
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_labels_non_finite_poses_and_corrupt_snapshots_are_errors() {
    let dir = temp_dir("bad");
    let mut s = LandmarkStore::open(&dir, 1000).unwrap();
    let long = "x".repeat(129);
    let results = s.add(batch(&[("", 0.0), ("a\nb", 0.0), (&long, 0.0), ("ok", 1.0)]));
    assert!(
        results[..3]
            .iter()
            .all(|r| matches!(r, Err(LandmarkError::BadLabel(_)))),
        "{results:?}"
    );
    assert!(results[3].is_ok());
    assert!(matches!(
        add_one(&mut s, mark("nan", f64::NAN)),
        Err(LandmarkError::Unstorable)
    ));
    assert_eq!(labels(&s), ["ok"]);
    drop(s);
    assert_eq!(labels(&LandmarkStore::open(&dir, 1000).unwrap()), ["ok"]);
    fs::write(dir.join(SNAPSHOT), b"{ torn").unwrap();
    let e = LandmarkStore::open(&dir, 1000).unwrap_err();
    assert!(e.to_string().contains("not a marks file"), "{e}");
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_snapshot_alone_loads_as_the_set() {
    let dir = temp_dir("snapshot");
    fs::create_dir_all(&dir).unwrap();
    let set = vec![mark("door", 1.0), mark("dock", 2.0)];
    fs::write(dir.join(SNAPSHOT), serde_json::to_vec_pretty(&set).unwrap()).unwrap();
    let mut s = LandmarkStore::open(&dir, 1000).unwrap();
    assert_eq!(s.marks(), set);
    add_one(&mut s, mark("door", 3.0)).unwrap();
    assert_eq!(labels(&s), ["dock", "door"]);
    fs::remove_dir_all(&dir).unwrap();
}

/// Found by the `request` fuzz target: the socket took a label of 128 characters that is longer than 128 bytes,
/// which the store then refused. One rule decides both.
#[test]
fn a_label_the_socket_takes_is_one_the_store_takes() {
    let request = format!("?MARK={{\"label\":\"\\u242202;{}\"}}\n", "R".repeat(124));
    let Ok(crate::protocol::request::Request::Mark(m)) = crate::protocol::request::parse_request(request.as_bytes())
    else {
        panic!("{request} is a mark");
    };
    assert_eq!((m.label.chars().count(), m.label.len()), (128, 130));
    let dir = temp_dir("socket-label");
    let mut s = LandmarkStore::open(&dir, 1000).unwrap();
    add_one(&mut s, mark(&m.label, 1.0)).unwrap();
    let too_long = format!("{}R", m.label);
    assert!(matches!(
        add_one(&mut s, mark(&too_long, 1.0)),
        Err(LandmarkError::BadLabel(crate::landmarks::LabelError::Length))
    ));
    fs::remove_dir_all(&dir).unwrap();
}
