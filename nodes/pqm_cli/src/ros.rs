//! `pqm goal` and `pqm echo`: stand-ins for `ros2 topic pub` and `ros2
//! topic echo` on the suite's topics where ROS 2 is not installed.

use anyhow::{anyhow, bail, Result};
use clap::Args;
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::msg::{Goal, State, Target};
use pqm_msgs::Message;
use pqm_nodes::runtime::node::{NodeSpec, RosNode};
use pqm_nodes::runtime::take::take_timeout;
use pqm_nodes::topics::{self, TopicSpec};
use std::time::{Duration, Instant};

#[derive(Debug, Args)]
pub struct GoalArgs {
    /// Task: reach, push, slide, pick_and_place, or one the suite defines in
    /// a task file (e.g. `lift`, `carry` of params/tasks.yaml).
    pub task: String,
    /// Target values of the task's goal coordinates (Fetch: x y z in metres).
    #[arg(allow_negative_numbers = true, num_args = 1..)]
    pub values: Vec<f64>,
    #[command(flatten)]
    pub dds: DdsArgs,
    /// Follow the arm: print the distance of the achieved goal to this goal
    /// on every state of the episode that pursues it, until it is within
    /// 0.05 m (exit 0) or the episode ends or --timeout passes (exit 1).
    #[arg(long)]
    pub follow: bool,
    /// Seconds to wait for the aimer's answer (and, with --follow, for the goal).
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// With --follow: print every n-th step's distance.
    #[arg(long, default_value_t = 1)]
    pub every: u32,
    /// Send the goal through the action `pqm/achieve_goal` (fetch_sim
    /// serving): print its feedback every --every steps and its result;
    /// exit 0 when it succeeded, 1 otherwise; Ctrl-C cancels it.
    #[arg(long, conflicts_with = "follow")]
    pub action: bool,
    /// With --action: success distance in metres (0: the task's own).
    #[arg(long, default_value_t = 0.0, requires = "action")]
    pub tolerance: f64,
    /// With --action: seconds of simulated time the arm has (0: the
    /// episode's length).
    #[arg(long, default_value_t = 0.0, requires = "action")]
    pub time_limit: f64,
}

#[derive(Debug, Args)]
pub struct EchoArgs {
    /// Topic: pqm/goal, pqm/state, pqm/target, pqm/action, pqm/transitions,
    /// pqm/weights, /clock, joint_states, camera/image_raw,
    /// camera/camera_info, /diagnostics, /tf, /tf_static,
    /// /robot_description, pqm/markers.
    /// Images print without their pixels
    /// (`data_bytes` instead), as `ros2 topic echo --no-arr` does.
    pub topic: String,
    /// Stop after this many messages (default: until Ctrl-C; 1 with --save).
    #[arg(long)]
    pub count: Option<usize>,
    /// camera/image_raw only: write the latest frame to this PNG file.
    #[arg(long)]
    pub save: Option<std::path::PathBuf>,
    /// camera/image_raw only: write every frame received, until --count,
    /// --timeout without a frame, or Ctrl-C, to this animated GIF (frames
    /// last as long as the stamps between them say).
    #[arg(long)]
    pub gif: Option<std::path::PathBuf>,
    /// Give up after this many seconds without a message.
    #[arg(long)]
    pub timeout: Option<f64>,
    #[command(flatten)]
    pub dds: DdsArgs,
}

/// Where a command's DDS participant joins the suite (`pqm goal`, `echo`,
/// `record`, `bag play`).
#[derive(Debug, Args)]
pub struct DdsArgs {
    /// DDS domain (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// Namespace of the suite (as `-r __ns:=` of its nodes): relative topic
    /// names resolve in it.
    #[arg(long, default_value = "/")]
    pub namespace: String,
    /// DDS Security enclave, used when ROS_SECURITY_ENABLE=true (default:
    /// the command's node name under the namespace, e.g. /pqm_goal;
    /// docs/SECURITY.md).
    #[arg(long)]
    pub enclave: Option<String>,
}

/// A node named `name` joining the suite as `dds` says.
pub(crate) fn client(name: &'static str, dds: &DdsArgs) -> Result<RosNode> {
    let spec = NodeSpec {
        name,
        about: "pqm command-line client",
        params: vec![],
        topics: vec![],
    };
    let mut args: Vec<String> = ["--ros-args", "-r", &format!("__ns:={}", dds.namespace)]
        .iter()
        .map(|s| s.to_string())
        .collect();
    if let Some(e) = &dds.enclave {
        args.extend(["--enclave".to_string(), e.clone()]);
    }
    RosNode::start_on_domain(&spec, &args, dds.domain_id)
}

pub fn goal(args: GoalArgs) -> Result<()> {
    if args.action {
        return crate::goal_action::send(&args);
    }
    let mut node = client("pqm_goal", &args.dds)?;
    let goal_pub = node.publisher::<Goal>(&topics::GOAL)?;
    let target_sub = node.subscription::<Target>(&topics::TARGET)?;
    let state_sub = node.subscription::<State>(&topics::STATE)?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout);
    let t = send_goal(&node, &args, &goal_pub, &target_sub, deadline)?;
    println!(
        "target for {} {:?}: {:?} (estimated steps to go {:.1})",
        t.task, t.goal, t.target_state, t.steps_to_go
    );
    if !args.follow {
        return Ok(());
    }
    follow(&node, &args, &state_sub, &t, deadline)
}

/// Publishes the goal until an aimer answers it (discovery takes a
/// moment) and returns the aimer's target; the error says what to check.
fn send_goal(
    node: &RosNode,
    args: &GoalArgs,
    goal_pub: &pqm_nodes::Publisher<Goal>,
    target_sub: &pqm_nodes::Subscription<Target>,
    deadline: Instant,
) -> Result<Target> {
    let goal = Goal {
        stamp: Time::now(),
        task: args.task.clone(),
        values: args.values.clone(),
    };
    let mut answered = None;
    while answered.is_none() && Instant::now() < deadline && node.running() {
        goal_pub
            .publish(goal.clone())
            .map_err(|e| anyhow!("cannot publish the goal: {e:?}"))?;
        let until = Instant::now() + Duration::from_millis(500);
        while Instant::now() < until {
            if let Some(Ok((t, _))) = take_timeout(target_sub, Duration::from_millis(50)) {
                let same = t.task == goal.task
                    && t.goal.len() == goal.values.len()
                    && t.goal
                        .iter()
                        .zip(&goal.values)
                        .all(|(a, b)| (f64::from(*a) - b).abs() < 1e-5);
                if same {
                    answered = Some(t);
                    break;
                }
            }
        }
    }
    answered.ok_or_else(|| {
        anyhow!(
            "no aimer answered the goal within {:.0} s (is an aimer_node with task `{}` running on domain {}?)",
            args.timeout,
            args.task,
            node.domain_id()
        )
    })
}

/// Follows the episode that pursues the target's goal until the goal is
/// reached or the episode ends (its states stop, or a new episode begins).
fn follow(
    node: &RosNode,
    args: &GoalArgs,
    state_sub: &pqm_nodes::Subscription<State>,
    t: &Target,
    deadline: Instant,
) -> Result<()> {
    let start = Instant::now();
    let mut episode = None;
    let (mut last, mut closest) = (None::<(u32, f32)>, f32::INFINITY);
    let mut quiet_since = Instant::now();
    while Instant::now() < deadline && node.running() {
        let Some(Ok((s, _))) = take_timeout(state_sub, Duration::from_millis(200)) else {
            if last.is_some() && quiet_since.elapsed() > Duration::from_secs(1) {
                break;
            }
            continue;
        };
        if s.desired_goal != t.goal || episode.is_some_and(|e| e != s.episode) {
            if last.is_some() {
                break;
            }
            continue;
        }
        episode = Some(s.episode);
        quiet_since = Instant::now();
        let dist = s.goal_distance();
        closest = closest.min(dist);
        last = Some((s.step, dist));
        if s.step % args.every.max(1) == 0 || dist < GOAL_TOLERANCE {
            // Fetch observations start with the gripper's position.
            let gripper = match s.observation.get(..3) {
                Some(p) => format!(", gripper at ({:.3}, {:.3}, {:.3})", p[0], p[1], p[2]),
                None => String::new(),
            };
            println!(
                "t={:5.2}s episode {} step {:3}: distance to goal {:.3} m{gripper}",
                start.elapsed().as_secs_f64(),
                s.episode,
                s.step,
                dist
            );
        }
        if dist < GOAL_TOLERANCE {
            println!("goal reached in {} steps", s.step);
            return Ok(());
        }
    }
    match last {
        Some((step, dist)) => bail!(
            "goal not reached: the episode ended at step {step} at {dist:.3} m from the goal (closest {closest:.3} m, tolerance {GOAL_TOLERANCE} m)"
        ),
        None => bail!(
            "no state pursued the goal within {:.0} s (is fetch_sim running in serve mode on this task?)",
            args.timeout
        ),
    }
}

/// Distance at which a Fetch goal counts as reached (the goal spaces' default).
const GOAL_TOLERANCE: f32 = pqm_envs::goal_space::DEFAULT_TOLERANCE as f32;

/// Takes messages of `topic` until `--count` (or Ctrl-C, or `--timeout`
/// without one), handing each to `on_message`.
fn echo_with<M: Message>(
    node: &mut RosNode,
    topic: &TopicSpec,
    args: &EchoArgs,
    mut on_message: impl FnMut(M) -> Result<()>,
) -> Result<()> {
    let sub = node.subscription::<M>(topic)?;
    let count = args.count.or(args.save.is_some().then_some(1));
    let mut n = 0usize;
    let mut last = Instant::now();
    while node.running() && count.is_none_or(|c| n < c) {
        match take_timeout(&sub, Duration::from_millis(200)) {
            Some(Ok((m, _))) => {
                on_message(m)?;
                n += 1;
                last = Instant::now();
            }
            Some(Err(e)) => eprintln!("undecodable sample: {e:?}"),
            None => {
                if let Some(t) = args.timeout {
                    if last.elapsed().as_secs_f64() > t {
                        bail!("no message on {} for {t} s", node.resolve(topic.name));
                    }
                }
            }
        }
    }
    Ok(())
}

/// Prints each message as one JSON line.
fn echo_as<M: Message>(node: &mut RosNode, topic: &TopicSpec, args: &EchoArgs) -> Result<()> {
    echo_with(node, topic, args, |m: M| {
        println!("{}", serde_json::to_string(&m)?);
        Ok(())
    })
}

/// Prints each image without its pixels; with `--save`, writes it as PNG
/// (each new frame replaces the last); with `--gif`, keeps it for the GIF
/// written at the end.
fn echo_images(node: &mut RosNode, topic: &TopicSpec, args: &EchoArgs) -> Result<()> {
    let mut kept: Vec<pqm_msgs::sensor_msgs::Image> = Vec::new();
    let taken = echo_with(node, topic, args, |mut m: pqm_msgs::sensor_msgs::Image| {
        let data = std::mem::take(&mut m.data);
        let mut line = serde_json::to_value(&m)?;
        line["data"] = serde_json::Value::Null;
        line["data_bytes"] = data.len().into();
        println!("{line}");
        if let Some(path) = &args.save {
            let (w, h) = (m.width as usize, m.height as usize);
            if m.encoding != "rgb8" || m.step as usize != 3 * w || data.len() != 3 * w * h {
                bail!(
                    "cannot save this image: encoding `{}`, step {}, {} bytes for {w}x{h} (expected rgb8, step {}, {} bytes)",
                    m.encoding,
                    m.step,
                    data.len(),
                    3 * w,
                    3 * w * h
                );
            }
            crate::frames::write_png(path, m.width, m.height, &data)?;
            eprintln!("saved {}x{} frame to {}", m.width, m.height, path.display());
        }
        if args.gif.is_some() {
            m.data = data;
            kept.push(m);
        }
        Ok(())
    });
    match (&args.gif, kept.is_empty()) {
        (Some(path), false) => {
            write_gif(path, &kept)?;
            eprintln!("wrote {} frames to {}", kept.len(), path.display());
            Ok(())
        }
        _ => taken,
    }
}

/// Camera frames as an animated GIF, each frame lasting the median time
/// between the frames' stamps.
fn write_gif(path: &std::path::Path, frames: &[pqm_msgs::sensor_msgs::Image]) -> Result<()> {
    let first = &frames[0];
    let mut gaps: Vec<u64> = frames
        .windows(2)
        .map(|w| {
            w[1].header
                .stamp
                .as_nanos()
                .saturating_sub(w[0].header.stamp.as_nanos())
        })
        .filter(|&g| g > 0)
        .collect();
    gaps.sort_unstable();
    let centiseconds = gaps
        .get(gaps.len() / 2)
        .map_or(10, |&g| (g / 10_000_000).max(2));
    let mut gif = crate::frames::GifWriter::with_delay(first.width, first.height, centiseconds)?;
    for f in frames {
        if (f.width, f.height) != (first.width, first.height) || f.encoding != "rgb8" {
            bail!(
                "camera frames changed size or encoding: {}x{} {} after {}x{} rgb8",
                f.width,
                f.height,
                f.encoding,
                first.width,
                first.height
            );
        }
        gif.push(&f.data)?;
    }
    gif.save(path)
}

pub fn echo(args: EchoArgs) -> Result<()> {
    let topic = topics::find(&args.topic).ok_or_else(|| {
        anyhow!(
            "unknown topic `{}`: known topics are {}",
            args.topic,
            topics::ALL
                .iter()
                .map(|t| t.name)
                .collect::<Vec<_>>()
                .join(", ")
        )
    })?;
    if (args.save.is_some() || args.gif.is_some()) && topic.type_name != "sensor_msgs/Image" {
        bail!(
            "--save and --gif write camera images: they take camera/image_raw, not {}",
            topic.name
        );
    }
    let mut node = client("pqm_echo", &args.dds)?;
    use pqm_msgs::{
        diagnostic_msgs, msg, rosgraph_msgs, sensor_msgs, std_msgs, tf2_msgs, visualization_msgs,
    };
    match topic.type_name {
        "pqm_msgs/Goal" => echo_as::<msg::Goal>(&mut node, topic, &args),
        "pqm_msgs/State" => echo_as::<msg::State>(&mut node, topic, &args),
        "pqm_msgs/Target" => echo_as::<msg::Target>(&mut node, topic, &args),
        "pqm_msgs/Action" => echo_as::<msg::Action>(&mut node, topic, &args),
        "pqm_msgs/TransitionBatch" => echo_as::<msg::TransitionBatch>(&mut node, topic, &args),
        "pqm_msgs/WeightsChunk" => echo_as::<msg::WeightsChunk>(&mut node, topic, &args),
        "rosgraph_msgs/Clock" => echo_as::<rosgraph_msgs::Clock>(&mut node, topic, &args),
        "sensor_msgs/JointState" => echo_as::<sensor_msgs::JointState>(&mut node, topic, &args),
        "sensor_msgs/Image" => echo_images(&mut node, topic, &args),
        "sensor_msgs/CameraInfo" => echo_as::<sensor_msgs::CameraInfo>(&mut node, topic, &args),
        "diagnostic_msgs/DiagnosticArray" => {
            echo_as::<diagnostic_msgs::DiagnosticArray>(&mut node, topic, &args)
        }
        "tf2_msgs/TFMessage" => echo_as::<tf2_msgs::TFMessage>(&mut node, topic, &args),
        "std_msgs/String" => echo_as::<std_msgs::String>(&mut node, topic, &args),
        "visualization_msgs/MarkerArray" => {
            echo_as::<visualization_msgs::MarkerArray>(&mut node, topic, &args)
        }
        other => bail!("no decoder for {other}"),
    }
}
