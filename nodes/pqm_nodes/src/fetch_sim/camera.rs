//! `fetch_sim`'s camera: `sensor_msgs/Image` (`rgb8`) on
//! `camera/image_raw` and `sensor_msgs/CameraInfo` on `camera/camera_info`,
//! drawn by MuJoCo's renderer on a thread of its own.
//!
//! The control loop only offers the physical state (a copy of qpos, qvel
//! and mocap) when a frame is due; the camera thread renders and publishes.
//! While it is still busy with the last frame the offer is dropped and
//! counted (`camera_frames_skipped`), so rendering can never delay a
//! control step. With `camera_hz: 0` no thread and no renderer exist.

use crate::counters::Counter;
use crate::runtime::node::{BadParameter, Health, RosNode};
use crate::runtime::params::{ParamSpec, Range};
use crate::topics;
use anyhow::{anyhow, Result};
use pqm_envs::fetch::render::{CameraChoice, FetchRenderer, Intrinsics, MAX_SIDE};
use pqm_envs::fetch::{FetchEnv, FetchModel, FetchState};
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::sensor_msgs::{CameraInfo, Image, RegionOfInterest};
use pqm_msgs::std_msgs::Header;
use std::path::Path;
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The camera's frame in `/tf` and in its messages' headers.
pub const FRAME_ID: &str = "camera";

crate::declare_params! {
    /// The camera's parameters (part of `fetch_sim`'s).
    pub struct CameraParams {
        /// frames per second on camera/image_raw and camera/camera_info,
        /// rendered on their own thread (0: off, no renderer made; the
        /// suite's serving launch turns it on)
        camera_hz: f64 = 0.0, Range::Double(0.0, 60.0);
        /// camera image width in pixels
        camera_width: u32 = 320u32, Range::Int(1, i64::from(MAX_SIDE));
        /// camera image height in pixels
        camera_height: u32 = 240u32, Range::Int(1, i64::from(MAX_SIDE));
        /// a camera of the MuJoCo model (e.g. head_camera_rgb); empty: a
        /// fixed view of the table, the arm and the goal
        camera_name: String = "", Range::Any;
        /// CPUs of the camera's rendering thread ([] = the node's
        /// cpu_affinity); it always runs as SCHED_IDLE, below every other
        /// thread
        camera_cpu_affinity: Vec<usize> = Vec::new(), Range::Int(0, 1023);
    }
}

/// The declarations of [`CameraParams`].
pub fn params() -> Vec<ParamSpec> {
    CameraParams::specs()
}

/// What the control loop hands the camera thread.
struct Shot {
    state: FetchState,
    stamp: Time,
}

/// The running camera, as the control loop sees it.
pub struct Camera {
    shots: SyncSender<Shot>,
    period: Duration,
    last: Option<Instant>,
    health: Arc<Health>,
}

/// Draws every shot offered and publishes it with its camera info (the
/// camera thread's loop, until the camera is dropped).
fn publish_frames(
    renderer: &mut FetchRenderer,
    inbox: std::sync::mpsc::Receiver<Shot>,
    image_pub: &ros2_client::Publisher<Image>,
    info_pub: &ros2_client::Publisher<CameraInfo>,
    (width, height): (u32, u32),
    health: &Health,
) {
    for shot in inbox {
        match renderer.render(&shot.state, None) {
            Ok(frame) => {
                let header = Header::new(shot.stamp, FRAME_ID);
                let info = camera_info(header.clone(), width, height, renderer.intrinsics());
                let _ = image_pub.publish(Image {
                    header,
                    height,
                    width,
                    encoding: "rgb8".into(),
                    is_bigendian: 0,
                    step: width * 3,
                    data: frame.rgb,
                });
                let _ = info_pub.publish(info);
                health.count(Counter::CameraFrames, 1);
            }
            Err(e) => health.warn(
                Counter::CameraErrors,
                format_args!("camera frame not drawn: {e}"),
            ),
        }
    }
}

impl Camera {
    /// Starts the camera thread if `camera_hz` > 0: the renderer is made
    /// there (its OpenGL context belongs to that thread), and a failure to
    /// make it — no GL driver, an unknown camera — stops start-up with the
    /// reason. `None` when the camera is off.
    pub fn start(node: &mut RosNode, task: FetchModel, assets: &Path) -> Result<Option<Self>> {
        let p = CameraParams::read(&node.params);
        let hz = p.camera_hz;
        if hz <= 0.0 {
            return Ok(None);
        }
        let (width, height) = (p.camera_width, p.camera_height);
        let choice = CameraChoice::parse(&p.camera_name);
        let cpus = p.camera_cpu_affinity.clone();
        let image_pub = node.publisher::<Image>(&topics::CAMERA_IMAGE)?;
        let info_pub = node.publisher::<CameraInfo>(&topics::CAMERA_INFO)?;
        let health = node.health.clone();
        let (shots, inbox) = sync_channel::<Shot>(1);
        let (ready_tx, ready) = sync_channel::<Result<(), anyhow::Error>>(1);
        let assets = assets.to_path_buf();
        let thread_health = health.clone();
        std::thread::Builder::new()
            .name("camera".into())
            .spawn(move || {
                if !cpus.is_empty() {
                    if let Err(e) = crate::runtime::scheduling::pin_current_thread_for(
                        "camera_cpu_affinity",
                        &cpus,
                    ) {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                }
                // Set up at normal priority (start-up waits for it: as an
                // idle-class thread it could wait for idle CPUs for
                // minutes on a busy machine), then render in the background.
                let mut renderer = match FetchRenderer::new(task, &assets, width, height, &choice) {
                    Ok(r) => {
                        crate::runtime::scheduling::run_in_background();
                        let _ = ready_tx.send(Ok(()));
                        r
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e.into()));
                        return;
                    }
                };
                publish_frames(
                    &mut renderer,
                    inbox,
                    &image_pub,
                    &info_pub,
                    (width, height),
                    &thread_health,
                );
            })?;
        match ready.recv() {
            Ok(Ok(())) => {}
            Ok(Err(reason)) => {
                return Err(BadParameter(format!("camera (camera_hz = {hz}): {reason:#}")).into())
            }
            Err(_) => {
                return Err(anyhow!(
                    "the camera thread ended before its renderer was made"
                ))
            }
        }
        tracing::info!(target: "pqm", hz, width, height, camera = %p.camera_name, "camera on");
        Ok(Some(Self {
            shots,
            period: Duration::from_secs_f64(1.0 / hz),
            last: None,
            health,
        }))
    }

    /// Offers the scene of `env` as a frame stamped `stamp`, if one is due;
    /// dropped (and counted) while the last one is still being drawn.
    pub fn offer(&mut self, env: &FetchEnv, stamp: Time) {
        if self.last.is_some_and(|at| at.elapsed() < self.period) {
            return;
        }
        self.last = Some(Instant::now());
        match self.shots.try_send(Shot {
            state: env.state(),
            stamp,
        }) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => self.health.count(Counter::CameraFramesSkipped, 1),
            Err(TrySendError::Disconnected(_)) => self
                .health
                .warn(Counter::CameraErrors, "the camera thread has ended"),
        }
    }
}

/// `CameraInfo` of an ideal pinhole camera (no distortion) with `k`'s
/// intrinsics; zeros before the first frame.
fn camera_info(header: Header, width: u32, height: u32, k: Option<Intrinsics>) -> CameraInfo {
    let Intrinsics { fx, fy, cx, cy } = k.unwrap_or(Intrinsics {
        fx: 0.0,
        fy: 0.0,
        cx: 0.0,
        cy: 0.0,
    });
    CameraInfo {
        header,
        height,
        width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    }
}
