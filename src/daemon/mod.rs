//! `locd run`: the device tasks, the fusion task and the socket server, wired together, and the shutdown that
//! stops the robot and leaves nothing behind.
//!
//! Start-up order: the socket first (so a second daemon fails before touching any device), then the recorder, the
//! device tasks, the fusion task and the server; READY goes to systemd once all are up. SIGTERM or SIGINT cancels one
//! token: the robot task commands zero velocity and CLOSE, the landmark writer finishes the marks queued, the recorder
//! flushes and syncs its file, the server stops accepting and removes its socket; the process exits 0 within
//! [`SHUTDOWN_DEADLINE`].

mod device_tasks;
pub mod estimator_fusion;
pub mod fusion_task;
pub mod landmark_writer;
pub mod navigation_task;
pub mod recording_channels;
pub mod systemd;

use crate::clock::Clock;
use crate::config::Config;
use crate::devices::robot::{MotionCommand, SonarRing};
use crate::devices::status::{DeviceState, DeviceStatus};
use crate::landmarks::{LandmarkError, LandmarkStore, MarkStore};
use crate::navigation::Navigator;
use crate::protocol::reply::EstimatorReport;
use crate::protocol::snapshot::PoseSnapshot;
use crate::recorder::{spawn_recorder, RecordingStatus};
use crate::server::nav_requests::NavHandle;
use crate::server::{self, ListenError, Listeners, ServerSources};
use fusion_task::{FusionTask, Heartbeat};
use landmark_writer::LandmarkWriter;
use navigation_task::NavigationTask;
use std::io;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use tokio::signal::unix::{signal, SignalKind};
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

/// Everything must have finished by then after SIGTERM (systemd's TimeoutStopSec is longer).
pub const SHUTDOWN_DEADLINE: Duration = Duration::from_millis(1500);
/// Measurements queued from the device tasks to the fusion task (a second of gyro at 100 Hz, ten times over).
const MEASUREMENT_QUEUE: usize = 1024;

/// Why the daemon could not start.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("installing the {signal} handler")]
    Signal {
        signal: &'static str,
        #[source]
        source: io::Error,
    },
    #[error(transparent)]
    Listen(#[from] ListenError),
    #[error("starting the recording in {dir}")]
    Recorder {
        dir: PathBuf,
        #[source]
        source: crate::recorder::RecorderError,
    },
    /// The landmark store in the state directory is unusable; start-up says so at once.
    #[error("landmarks in {dir}: {error}")]
    Landmarks { dir: PathBuf, error: LandmarkError },
    #[cfg(feature = "foxglove")]
    #[error(transparent)]
    LiveView(#[from] crate::live_view::publisher::LiveViewError),
}

/// Options of `locd run` beyond the config file.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// `--record DIR` (over `[recording] dir`).
    pub record: Option<PathBuf>,
    /// Receives a copy of every measurement the estimator handles, in order (`locd demo` scores the run with it).
    pub measurement_log: Option<mpsc::UnboundedSender<crate::measurement::Measurement>>,
}

/// Runs the daemon until SIGTERM or SIGINT. Must be called inside a tokio runtime.
pub async fn run(config: Config, options: RunOptions) -> Result<(), RunError> {
    let handler = |signal| move |source| RunError::Signal { signal, source };
    let mut terminate = signal(SignalKind::terminate()).map_err(handler("SIGTERM"))?;
    let mut interrupt = signal(SignalKind::interrupt()).map_err(handler("SIGINT"))?;
    let stop = CancellationToken::new();
    let on_signal = stop.clone();
    let signals = tokio::spawn(async move {
        tokio::select! {
            _ = terminate.recv() => tracing::info!("SIGTERM: shutting down"),
            _ = interrupt.recv() => tracing::info!("SIGINT: shutting down"),
        }
        on_signal.cancel();
    });
    let result = run_until(config, options, stop).await;
    signals.abort();
    result
}

/// Runs the daemon until `stop` is cancelled (the in-process form `locd demo` uses).
pub async fn run_until(config: Config, options: RunOptions, stop: CancellationToken) -> Result<(), RunError> {
    let clock = Clock::new();
    let cancel = CancellationToken::new();
    let tracker = TaskTracker::new();

    let listeners = Listeners::acquire(&config.server).await?;
    tracing::info!(
        "serving on {}{}",
        listeners.unix.path.display(),
        if listeners.unix.activated {
            " (socket activation)"
        } else {
            ""
        }
    );
    if let Some(tcp) = listeners.tcp.as_ref().and_then(|l| l.local_addr().ok()) {
        tracing::info!("serving gpsd clients on tcp {tcp}");
    }

    let record = options.record.as_ref().or(config.recording.dir.as_ref());
    let recorder = match record {
        Some(dir) => {
            let recorder = spawn_recorder(dir, config.recording.rotation(), cancel.clone(), &tracker)
                .await
                .map_err(|source| RunError::Recorder {
                    dir: dir.clone(),
                    source,
                })?;
            if let Some(file) = &recorder.status().borrow().file {
                tracing::info!(
                    "recording every device byte and the daemon's state to {}",
                    file.display()
                );
            }
            Some(recorder)
        }
        None => None,
    };

    let state_dir = &config.state.dir;
    let store = LandmarkStore::open(state_dir, config.state.max_marks).map_err(|error| RunError::Landmarks {
        dir: state_dir.clone(),
        error,
    })?;
    tracing::info!(
        "{} landmark(s) loaded from {}",
        store.marks().len(),
        state_dir.display()
    );
    let landmarks = LandmarkWriter::spawn(store, &tracker);

    let (measurements_tx, measurements) = mpsc::channel(MEASUREMENT_QUEUE);
    let device_tasks = device_tasks::spawn(&config, clock, &measurements_tx, recorder.is_some(), &cancel, &tracker);
    let devices = device_tasks.statuses.clone();
    // Only the device tasks send measurements: the fusion task's queue ends when the last device task does.
    drop(measurements_tx);
    let robot_commands = device_tasks.robot_commands;
    let sonar = device_tasks.sonar;

    let health = devices.iter().map(|d| (d.borrow().device, d.borrow().state)).collect();
    let (pose_tx, pose_rx) = watch::channel(Arc::new(PoseSnapshot::initial(health)));
    let (estimator_tx, estimator_rx) = watch::channel(EstimatorReport::default());
    let (queries_tx, queries) = mpsc::channel(16);
    let heartbeat = Heartbeat::default();
    let fusion = FusionTask {
        fusion: estimator_fusion::EstimatorFusion::new(config.estimator.clone()),
        measurements,
        queries,
        devices: devices.clone(),
        device_state_changed: device_tasks.state_changed.clone(),
        pose: pose_tx,
        estimator: estimator_tx,
        heartbeat: heartbeat.clone(),
        clock,
        log: options.measurement_log.clone(),
        recorder: recorder.clone(),
        landmarks,
    };
    tracker.spawn(fusion.run(cancel.clone()));
    let nav = spawn_navigation(
        &config,
        robot_commands,
        sonar,
        pose_rx.clone(),
        clock,
        &cancel,
        &tracker,
    );

    #[cfg(feature = "foxglove")]
    if let Some(live) = &config.foxglove {
        use crate::live_view::publisher::{LiveView, LiveViewSources};
        let view = LiveView::start(live).await?;
        tracing::info!("foxglove live view on ws://{}:{}", live.listen.ip(), view.port());
        let sources = LiveViewSources {
            pose: pose_rx.clone(),
            devices: devices.clone(),
            marks: queries_tx.clone(),
            navigation: nav.as_ref().map(|n| n.status.clone()),
        };
        tracker.spawn(view.run(sources, cancel.clone()));
    }

    #[cfg(feature = "zenoh")]
    if let Some(zenoh) = &config.zenoh {
        use crate::zenoh_publisher::task::{spawn, ZenohSources};
        let sources = ZenohSources {
            pose: pose_rx.clone(),
            devices: devices.clone(),
            marks: queries_tx.clone(),
        };
        spawn(zenoh.clone(), sources, cancel.clone(), &tracker);
    }

    let recording_status = match &recorder {
        Some(r) => r.status(),
        None => watch::channel(RecordingStatus::default()).1,
    };
    if let Some(recorder) = recorder {
        recording_channels::spawn_state_recorder(
            recorder,
            devices.clone(),
            nav.as_ref().map(|n| n.status.clone()),
            clock,
            cancel.clone(),
            &tracker,
        );
    }

    let sources = ServerSources {
        pose: pose_rx,
        devices: devices.clone(),
        estimator: estimator_rx,
        marks: queries_tx,
        clock,
        nav,
        control: server::control::Authoriser::new(&config.control)?,
        recording: recording_status,
    };
    let server = server::spawn(listeners, sources, &config.server, cancel.clone(), &tracker);
    spawn_status_reporter(devices.clone(), server.clone(), cancel.clone(), &tracker);

    systemd::ready(&status_line(&devices, server.clients()));
    systemd::spawn_watchdog(heartbeat, clock, cancel.clone(), &tracker);
    tracing::info!("ready: {}", status_line(&devices, 0));

    stop.cancelled().await;
    systemd::stopping();
    cancel.cancel();
    tracker.close();
    if tokio::time::timeout(SHUTDOWN_DEADLINE, tracker.wait()).await.is_err() {
        tracing::warn!(
            "{} task(s) still running after {SHUTDOWN_DEADLINE:?}; exiting anyway",
            tracker.len()
        );
    }
    tracing::info!("stopped");
    Ok(())
}

/// The navigation task, when `[navigation]` and a robot are configured.
fn spawn_navigation(
    config: &Config,
    robot_commands: Option<mpsc::Sender<MotionCommand>>,
    sonar: watch::Receiver<SonarRing>,
    pose: watch::Receiver<Arc<PoseSnapshot>>,
    clock: Clock,
    cancel: &CancellationToken,
    tracker: &TaskTracker,
) -> Option<NavHandle> {
    let nav_config = config.navigation.as_ref()?;
    let Some(commands) = robot_commands else {
        tracing::warn!("[navigation] is configured but no [robot]: nothing to drive");
        return None;
    };
    // The robot's own limits, when its model is configured; the robot task clamps to the model it finds anyway.
    let model = config
        .robot
        .as_ref()
        .and_then(|r| r.model.as_deref())
        .and_then(p2os::ModelParams::lookup);
    let nav_config = model.map_or_else(|| nav_config.clone(), |m| nav_config.within_model(&m));
    let (task, handle) = NavigationTask::new(Navigator::new(nav_config), pose, sonar, commands, clock);
    tracker.spawn(task.run(cancel.clone()));
    tracing::info!("navigation ready");
    Some(handle)
}

/// `robot: connected, gyro: absent (/dev/ttyUSB1), gps: disabled; 2 clients`
fn status_line(devices: &[watch::Receiver<DeviceStatus>], clients: u64) -> String {
    let mut parts: Vec<String> = devices
        .iter()
        .map(|d| {
            let d = d.borrow();
            let state = serde_json::to_value(d.state)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned));
            let state = state.unwrap_or_default();
            match d.state {
                DeviceState::Absent | DeviceState::Lost => format!("{}: {state} ({})", d.device, d.path),
                _ => format!("{}: {state}", d.device),
            }
        })
        .collect();
    if parts.is_empty() {
        parts.push("no devices configured".into());
    }
    format!("{}; {clients} client(s)", parts.join(", "))
}

/// Logs each device's state changes and keeps systemd's STATUS line current.
fn spawn_status_reporter(
    devices: Vec<watch::Receiver<DeviceStatus>>,
    server: server::ServerHandle,
    cancel: CancellationToken,
    tracker: &TaskTracker,
) {
    tracker.spawn(async move {
        let mut last: Vec<DeviceState> = devices.iter().map(|d| d.borrow().state).collect();
        for d in &devices {
            let d = d.borrow();
            if d.state == DeviceState::Absent {
                tracing::warn!("{}: {} not present; waiting for it", d.device, d.path);
            }
        }
        let mut last_line = String::new();
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        loop {
            tokio::select! {
                _ = cancel.cancelled() => break,
                _ = tick.tick() => {}
            }
            for (d, was) in devices.iter().zip(last.iter_mut()) {
                let d = d.borrow();
                if d.state != *was {
                    tracing::info!(
                        "{}: {:?} -> {:?}{}",
                        d.device,
                        was,
                        d.state,
                        d.message.as_deref().map(|m| format!(" ({m})")).unwrap_or_default()
                    );
                    *was = d.state;
                }
            }
            let line = status_line(&devices, server.clients());
            if line != last_line {
                systemd::status(&line);
                last_line = line;
            }
        }
    });
}
