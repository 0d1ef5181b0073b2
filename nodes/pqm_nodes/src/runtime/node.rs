//! The shared runner of every node: `--ros-args`, `ROS_DOMAIN_ID`,
//! declared parameters (served to `ros2 param`), `tracing` logs to stderr
//! and `/rosout`, health on `/diagnostics`, clean shutdown on SIGINT and
//! SIGTERM. A node's own code only creates its topics and runs its loop.

pub use crate::runtime::health::Health;
use crate::runtime::logging::{init_logging, ROSOUT};
use crate::runtime::params::{ParamSources, ParamSpec, Params};
use crate::runtime::ros_args::{domain_id_from_env, resolve_topic, RosArgs};
use crate::runtime::security::{Security, SecurityEnv};
use crate::topics::{self, TopicSpec};
use anyhow::{anyhow, bail, Context as _, Result};
use pqm_msgs::diagnostic_msgs::DiagnosticArray;
use pqm_msgs::std_msgs::Header;
use pqm_msgs::Message;
use ros2_client::qos::QosProfile;
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    ServiceMapping, Subscription,
};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What a node is: its default name, a one-line description and its
/// parameters.
#[derive(Debug, Clone)]
pub struct NodeSpec {
    pub name: &'static str,
    pub about: &'static str,
    pub params: Vec<ParamSpec>,
    /// Topics it uses, for `--help`.
    pub topics: Vec<&'static TopicSpec>,
}

impl NodeSpec {
    /// Every parameter the node declares: its own, then the runner's
    /// (`use_sim_time`, and [`crate::runtime::scheduling::params`]: `cpu_affinity`,
    /// `thread_priority`).
    pub fn all_params(&self) -> Vec<ParamSpec> {
        let mut all = self.params.clone();
        all.extend(TimeParams::specs());
        all.extend(LifecycleParams::specs());
        all.extend(crate::runtime::scheduling::params());
        all
    }

    /// `--help`: usage, parameters with type, default, range and meaning.
    pub fn help(&self) -> String {
        let mut s = format!(
            "{}: {}\n\nUsage: {} [--ros-args [--params-file FILE] [-p NAME:=VALUE]... [-r __ns:=/NS] [-r __node:=NAME] [-r FROM:=TO]... [--log-level LEVEL]]\n\nEnvironment: ROS_DOMAIN_ID (0..=232, default 0).\n\nParameters:\n",
            self.name, self.about, self.name
        );
        for p in &self.all_params() {
            s += &format!(
                "  {} ({}, default {}{}): {}\n      allowed: {}\n",
                p.name,
                p.type_name(),
                crate::runtime::params::show(&p.default),
                if p.read_only { ", read-only" } else { "" },
                p.description,
                p.allowed()
            );
        }
        s += "\nTopics:\n";
        for t in &self.topics {
            s += &format!("  {} [{}]: {}\n", t.name, t.type_name, t.about);
        }
        s
    }
}

crate::declare_params! {
    /// Whether the node is a managed (lifecycle) node.
    pub struct LifecycleParams {
        /// a managed node: starts unconfigured and follows ~/change_state
        /// (configure, activate, deactivate, cleanup, shutdown), as a
        /// lifecycle manager drives it; false: configures and runs at once
        managed: bool = false, crate::runtime::params::Range::Any;
    }
}

crate::declare_params! {
    /// ROS's own parameter of every node.
    pub struct TimeParams {
        /// stamps (states, targets, actions, /tf, /diagnostics, /rosout)
        /// carry simulation time from /clock, which fetch_sim publishes;
        /// false: wall time
        use_sim_time: bool = true, crate::runtime::params::Range::Any;
    }
}

/// A ROS time as a message stamp (times before the epoch read as 0).
pub fn stamp_of(t: ros2_client::ROSTime) -> pqm_msgs::builtin_interfaces::Time {
    pqm_msgs::builtin_interfaces::Time::from_nanos(u64::try_from(t.to_nanos()).unwrap_or(0))
}

/// A started node.
pub struct RosNode {
    pub params: Params,
    pub health: Arc<Health>,
    node: Node,
    _context: Context,
    namespace: String,
    name: String,
    remaps: Vec<(String, String)>,
    shutdown: Arc<AtomicBool>,
    domain_id: u16,
    /// The request layout of this node's services (`RMW_IMPLEMENTATION`).
    service_mapping: ServiceMapping,
    /// The state machine of a managed node (`managed: true`).
    lifecycle: Option<Arc<crate::runtime::lifecycle::Lifecycle>>,
}

/// A topic seen in DDS discovery, with what all its writers offer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DiscoveredTopic {
    /// The ROS name (`/pqm/state`).
    pub name: String,
    /// `package/Type`.
    pub type_name: String,
    /// Whether every writer is reliable, and transient-local.
    pub reliable: bool,
    pub transient_local: bool,
    pub writers: usize,
}

/// `package/Type` of a DDS message type name `package::msg::dds_::Type_`.
fn ros_type_of_dds(dds: &str) -> Option<String> {
    let (package, rest) = dds.split_once("::msg::dds_::")?;
    Some(format!("{package}/{}", rest.strip_suffix('_')?))
}

/// `/ns/name` as a ros2-client `Name`.
fn to_name(resolved: &str) -> Result<Name> {
    let (ns, base) = resolved.rsplit_once('/').unwrap_or(("", resolved));
    let ns = if ns.is_empty() { "/" } else { ns };
    Name::new(ns, base).map_err(|e| anyhow!("topic name `{resolved}`: {e:?}"))
}

fn type_name<M: Message>() -> MessageTypeName {
    MessageTypeName::new(M::PACKAGE, M::NAME)
}

/// The DDS context's options: the domain, and the enclave's files when
/// security is on.
/// The request/reply layout of the parameter services for the RMW the
/// other ROS 2 processes use: `RMW_IMPLEMENTATION=rmw_cyclonedds_cpp` gives
/// Cyclone's (a `{guid, seq}` header before the payload), anything else or
/// unset Fast DDS's, as ROS 2 itself picks its RMW.
pub fn parameter_service_mapping(rmw_implementation: Option<&str>) -> ServiceMapping {
    match rmw_implementation {
        Some("rmw_cyclonedds_cpp") => ServiceMapping::Cyclone,
        _ => ServiceMapping::Enhanced,
    }
}

fn context_options(domain_id: u16, security: &Security) -> ContextOptions {
    // Every endpoint announces its type hash (REP 2011) in USER_DATA.
    let options = ContextOptions::new()
        .domain_id(domain_id)
        .endpoint_user_data(pqm_msgs::type_hash::endpoint_user_data);
    match security {
        Security::Off => options,
        #[cfg(feature = "security")]
        // SROS2 keys are not encrypted (RustDDS reads no password either).
        Security::On { dir, .. } => options.enable_security(dir, String::new()),
        #[cfg(not(feature = "security"))]
        Security::On { .. } => {
            unreachable!("Security::resolve refuses security without the feature")
        }
    }
}

/// The DDS domain `domain_id`, with DDS Security as the `ROS_SECURITY_*`
/// settings and the enclave say (a Permissive fallback is warned about).
fn join_domain(
    domain_id: u16,
    security_env: &SecurityEnv,
    enclave: Option<&str>,
    fqn: &str,
) -> Result<Context> {
    let (security, warning) =
        Security::resolve(security_env, enclave, fqn).with_context(|| fqn.to_string())?;
    if let Some(w) = warning {
        tracing::warn!(target: "pqm", "{w}");
    }
    let context = Context::with_options(context_options(domain_id, &security)).map_err(|e| {
        anyhow!(
            "cannot join DDS domain {domain_id}{}: {e:?}",
            security.describe()
        )
    })?;
    if let Security::On { enclave, .. } = &security {
        tracing::info!(target: "pqm", enclave, "DDS Security on");
    }
    Ok(context)
}

/// The node's options: every declared parameter with its value, served
/// in `service_mapping`'s layout, checked on every change (read-only ones
/// refused once the returned flag says the node has started). The one
/// `/rosout` writer is the suite's own ([`spin_and_log`]), so that
/// `tracing` events reach it with their source.
fn node_options(
    spec: &NodeSpec,
    params: &Params,
    service_mapping: ServiceMapping,
) -> (NodeOptions, Arc<AtomicBool>) {
    let mut options = NodeOptions::new()
        .enable_rosout(false)
        .start_parameter_services(true)
        .parameter_service_mapping(service_mapping);
    for (k, v) in params.values() {
        options = options.declare_parameter(k, v.clone());
    }
    let specs = spec.all_params();
    // Declaring runs the validator too: read-only applies once started.
    let started = Arc::new(AtomicBool::new(false));
    let started_v = Arc::clone(&started);
    options = options.parameter_validator(Box::new(move |name, value| {
        let Some(s) = specs.iter().find(|s| s.name == name) else {
            return Err(format!("no parameter `{name}`"));
        };
        if s.read_only && started_v.load(Ordering::Relaxed) {
            return Err(format!("parameter `{name}` is read-only"));
        }
        s.check(value).map_err(|e| e.to_string())
    }));
    (options, started)
}

/// Starts the node's spinner thread (parameter services, `/clock`) and its
/// `/rosout` writer.
fn spin_and_log(node: &mut Node, context: &Context, fqn: &str) -> Result<()> {
    let spinner = node
        .spinner()
        .map_err(|e| anyhow!("cannot start the spinner of {fqn}: {e:?}"))?;
    std::thread::Builder::new()
        .name("ros-spinner".into())
        .spawn(move || {
            let _ = smol::block_on(spinner.spin());
        })
        .context("spinner thread")?;
    let rosout = node
        .create_publisher::<ros2_client::Log>(
            &context.get_rosout_topic(),
            Some(topics::latched(1000)),
        )
        .map_err(|e| anyhow!("cannot create the /rosout writer: {e:?}"))?;
    let _ = ROSOUT.set((
        Mutex::new(rosout),
        fqn.trim_start_matches('/').replace('/', "."),
        node.time_source(),
    ));
    Ok(())
}

impl RosNode {
    /// Starts a node from the process's command line; `--help` prints the
    /// node's parameters and topics and exits.
    pub fn from_env(spec: &NodeSpec) -> Result<Self> {
        let args: Vec<String> = std::env::args().skip(1).collect();
        if args.iter().any(|a| a == "--help" || a == "-h") {
            print!("{}", spec.help());
            std::process::exit(0);
        }
        Self::start(spec, &args)
    }

    /// Starts a node: parses `args`, resolves parameters, joins the DDS
    /// domain, declares and serves parameters, and starts the spinner,
    /// the diagnostics publisher and the signal handlers.
    pub fn start(spec: &NodeSpec, args: &[String]) -> Result<Self> {
        Self::start_on_domain(spec, args, None)
    }

    /// [`RosNode::start`] on a given DDS domain (`None`: `ROS_DOMAIN_ID`,
    /// else 0), for clients and tests that join several domains in one
    /// process.
    pub fn start_on_domain(spec: &NodeSpec, args: &[String], domain: Option<u16>) -> Result<Self> {
        Self::start_with_security(spec, args, domain, &SecurityEnv::from_process())
    }

    /// [`RosNode::start_on_domain`] with the DDS Security settings given
    /// instead of read from `ROS_SECURITY_*` (several identities in one
    /// process, as in tests).
    pub fn start_with_security(
        spec: &NodeSpec,
        args: &[String],
        domain: Option<u16>,
        security_env: &SecurityEnv,
    ) -> Result<Self> {
        let ros = RosArgs::parse(args).with_context(|| spec.name.to_string())?;
        init_logging(ros.log_level.as_deref());
        if let Some(extra) = ros.rest.first() {
            bail!(
                "{}: unexpected argument `{extra}` (node options go after --ros-args; see --help)",
                spec.name
            );
        }
        let namespace = ros.namespace.clone().unwrap_or_else(|| "/".into());
        let name = ros.node_name.clone().unwrap_or_else(|| spec.name.into());
        let fqn = format!("{}/{name}", namespace.trim_end_matches('/'));
        let (params, warnings) = Params::resolve(
            &spec.all_params(),
            &fqn,
            &ParamSources {
                files: &ros.params_files,
                overrides: &ros.overrides,
            },
        )
        .with_context(|| fqn.clone())?;
        for w in warnings {
            tracing::warn!(target: "pqm", "{w}");
        }
        // Before the DDS participant starts its threads: they inherit it.
        let scheduling =
            crate::runtime::scheduling::apply(&params).map_err(|e| anyhow!("{fqn}: {e}"))?;
        if let Some(w) = &scheduling.warning {
            tracing::warn!(target: "pqm", "{w}");
        }
        let domain_id = match domain {
            Some(d) => d,
            None => domain_id_from_env()?,
        };
        let context = join_domain(domain_id, security_env, ros.enclave.as_deref(), &fqn)?;
        let service_mapping =
            parameter_service_mapping(std::env::var("RMW_IMPLEMENTATION").ok().as_deref());
        let (options, started) = node_options(spec, &params, service_mapping);
        let node_name =
            NodeName::new(&namespace, &name).map_err(|e| anyhow!("node name {fqn}: {e:?}"))?;
        let mut node = context
            .new_node(node_name, options)
            .map_err(|e| anyhow!("cannot create node {fqn}: {e:?}"))?;
        started.store(true, Ordering::Relaxed);
        spin_and_log(&mut node, &context, &fqn)?;
        let shutdown = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(sig, Arc::clone(&shutdown)).context("signal handler")?;
        }
        let mut this = Self {
            params,
            health: Arc::new(Health::default()),
            node,
            _context: context,
            namespace,
            name,
            remaps: ros.remaps,
            shutdown,
            domain_id,
            service_mapping,
            lifecycle: None,
        };
        this.start_diagnostics()?;
        for s in this.params.specs() {
            tracing::debug!(target: "pqm", parameter = s.name, value = %crate::runtime::params::show(this.params.get(s.name)), source = this.params.source(s.name), "parameter");
        }
        tracing::info!(target: "pqm", node = %this.fqn(), domain_id, cpus = ?scheduling.cpus, fifo_priority = ?scheduling.fifo_priority, "started");
        Ok(this)
    }

    /// `/ns/name`.
    pub fn fqn(&self) -> String {
        format!("{}/{}", self.namespace.trim_end_matches('/'), self.name)
    }

    /// The request/reply layout of this node's services, parameter
    /// services included ([`parameter_service_mapping`]).
    pub fn service_mapping(&self) -> ServiceMapping {
        self.service_mapping
    }

    /// The DDS domain.
    pub fn domain_id(&self) -> u16 {
        self.domain_id
    }

    /// The topic name after namespace and remapping.
    pub fn resolve(&self, topic: &str) -> String {
        resolve_topic(topic, &self.namespace, &self.name, &self.remaps)
    }

    /// A name (a service's, an action's) after namespace and remapping.
    pub fn name_of(&self, relative: &str) -> Result<Name> {
        to_name(&self.resolve(relative))
    }

    /// A writer on `topic` with the topic's writer QoS.
    pub fn publisher<M: Message>(&mut self, topic: &TopicSpec) -> Result<Publisher<M>> {
        debug_assert_eq!(M::full_name(), topic.type_name);
        self.publisher_named(topic.name, &topic.writer)
    }

    /// A reader on `topic` with the topic's reader QoS.
    pub fn subscription<M: Message>(&mut self, topic: &TopicSpec) -> Result<Subscription<M>> {
        debug_assert_eq!(M::full_name(), topic.type_name);
        self.subscription_named(topic.name, &topic.reader)
    }

    /// A reader of `topic` with `qos` (a topic of the suite's table, or
    /// one named at run time: a recorder's, found by discovery).
    pub fn subscription_named<M: Message>(
        &mut self,
        topic: &str,
        qos: &QosProfile,
    ) -> Result<Subscription<M>> {
        let (resolved, t) = self.topic::<M>(topic, qos)?;
        self.node
            .create_subscription(&t, Some(qos.clone()))
            .map_err(|e| anyhow!("reader on {resolved}: {e:?}"))
    }

    /// A writer of `topic` with `qos` (a topic of the suite's table, or
    /// one named at run time: a bag player's).
    pub fn publisher_named<M: Message>(
        &mut self,
        topic: &str,
        qos: &QosProfile,
    ) -> Result<Publisher<M>> {
        let (resolved, t) = self.topic::<M>(topic, qos)?;
        self.node
            .create_publisher(&t, Some(qos.clone()))
            .map_err(|e| anyhow!("writer on {resolved}: {e:?}"))
    }

    /// The DDS topic of `topic` (resolved in the node's namespace and
    /// remappings) for type `M`, with the resolved name.
    fn topic<M: Message>(
        &mut self,
        topic: &str,
        qos: &QosProfile,
    ) -> Result<(String, ros2_client::dds::rustdds::Topic)> {
        let resolved = self.resolve(topic);
        let t = self
            .node
            .create_topic(&to_name(&resolved)?, type_name::<M>(), qos)
            .map_err(|e| anyhow!("topic {resolved}: {e:?}"))?;
        Ok((resolved, t))
    }

    /// Readers of `topic` that discovery has seen, any participant's (a
    /// count by name, usable before a writer's first match).
    pub fn discovered_readers(&self, topic: &str) -> usize {
        self.node.subscription_count(&self.resolve(topic))
    }

    /// The topics other participants write, as DDS discovery has seen them
    /// so far (ROS topics only: `rt/` names, `pkg::msg::dds_::Name_` types).
    pub fn discovered_topics(&self) -> Vec<DiscoveredTopic> {
        use ros2_client::dds::rustdds::{self, RTPSEntity};
        let participant = self._context.domain_participant();
        let own = participant.guid().prefix;
        let mut found: BTreeMap<(String, String), DiscoveredTopic> = BTreeMap::new();
        for w in participant.discovered_writers() {
            let p = &w.publication_topic_data;
            if p.key.prefix == own {
                continue;
            }
            let (Some(name), Some(type_name)) = (
                p.topic_name.strip_prefix("rt"),
                ros_type_of_dds(&p.type_name),
            ) else {
                continue;
            };
            let reliable = matches!(
                p.reliability,
                Some(rustdds::policy::Reliability::Reliable { .. })
            );
            let latched = matches!(
                p.durability,
                Some(rustdds::policy::Durability::TransientLocal)
            );
            let t = found
                .entry((name.to_string(), type_name.clone()))
                .or_insert(DiscoveredTopic {
                    name: name.to_string(),
                    type_name,
                    reliable: true,
                    transient_local: true,
                    writers: 0,
                });
            t.reliable &= reliable;
            t.transient_local &= latched;
            t.writers += 1;
        }
        found.into_values().collect()
    }

    /// The ros2-client node underneath, for what the runner does not wrap
    /// (service clients, such as a parameter client in the tests).
    pub fn ros2(&mut self) -> &mut Node {
        &mut self.node
    }

    /// Readers matched by `publisher` so far. Discovery is asynchronous,
    /// and a volatile reader misses what was published before it matched.
    pub fn matched_readers<M: Message>(&self, publisher: &Publisher<M>) -> usize {
        publisher.get_subscription_count(&self.node)
    }

    /// The node's time as a stamp: the latest `/clock` with `use_sim_time`
    /// (zero before the first), else wall time.
    pub fn now(&self) -> pqm_msgs::builtin_interfaces::Time {
        stamp_of(self.node.time_now())
    }

    /// Whether stamps carry simulation time (`use_sim_time`).
    pub fn sim_time(&self) -> bool {
        TimeParams::read(&self.params).use_sim_time
    }

    /// False once SIGINT or SIGTERM arrived.
    pub fn running(&self) -> bool {
        !self.shutdown.load(Ordering::Relaxed)
    }

    /// Called at the top of a node's loop: whether to go on. True while
    /// running and (a managed node) active; an inactive managed node is
    /// held here, `idle` called every few ms, until activated (true) or
    /// cleaned up / shut down (false: the loop ends, the node's set-up is
    /// dropped). Its first call ends the `configure` transition.
    pub fn gate(&self, idle: impl FnMut()) -> bool {
        match &self.lifecycle {
            None => self.running(),
            Some(lc) => lc.gate(idle),
        }
    }

    /// Whether the node is a managed node that is not active (what it
    /// answers then: NOT_ACTIVE).
    pub fn inactive(&self) -> bool {
        self.lifecycle
            .as_ref()
            .is_some_and(|lc| lc.state() != pqm_msgs::lifecycle_msgs::state::ACTIVE)
    }

    /// The shutdown flag (set by SIGINT/SIGTERM), for loops on other threads.
    pub fn shutdown_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.shutdown)
    }

    /// A current parameter value (it may have been changed by `ros2 param
    /// set` when the parameter is dynamic).
    pub fn live_param(&self, name: &str) -> ros2_client::ParameterValue {
        self.node
            .get_parameter(name)
            .unwrap_or_else(|| self.params.get(name).clone())
    }

    fn start_diagnostics(&mut self) -> Result<()> {
        let writer = self.publisher::<DiagnosticArray>(&topics::DIAGNOSTICS)?;
        let health = Arc::clone(&self.health);
        let stop = Arc::clone(&self.shutdown);
        let name = self.fqn().trim_start_matches('/').replace('/', ".");
        let clock = self.node.time_source();
        std::thread::Builder::new()
            .name("diagnostics".into())
            .spawn(move || {
                let publish = || {
                    let _ = writer.publish(DiagnosticArray {
                        header: Header::new(stamp_of(clock.now()), ""),
                        status: vec![health.snapshot(&name)],
                    });
                };
                while !stop.load(Ordering::Relaxed) {
                    publish();
                    for _ in 0..10 {
                        if stop.load(Ordering::Relaxed) || health.take_flush() {
                            break;
                        }
                        std::thread::sleep(Duration::from_millis(100));
                    }
                }
                // The last counts, on the way out.
                publish();
            })
            .context("diagnostics thread")?;
        Ok(())
    }
}

/// A parameter value that `run` found invalid together with the others
/// (each value alone passed its declared range): `main` reports it as a
/// bad parameter, exit code 2, like one refused at start-up.
#[derive(Debug)]
pub struct BadParameter(pub String);

impl std::fmt::Display for BadParameter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadParameter {}

/// A node executable's `main`: starts the node (a bad argument or
/// parameter stops here with exit code 2 and a message naming it), runs
/// it (a failure: exit code 1), and exits 0 after a clean shutdown.
pub fn main(spec: &NodeSpec, run: fn(&mut RosNode) -> Result<()>) -> std::process::ExitCode {
    // One compute thread per node: the suite shares the machine's cores.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let mut node = match RosNode::from_env(spec) {
        Ok(n) => n,
        Err(e) => {
            eprintln!("{}: error: {e:#}", spec.name);
            return std::process::ExitCode::from(2);
        }
    };
    let name = node.fqn();
    let outcome = if node.params.bool("managed") {
        run_managed(&mut node, run)
    } else {
        run(&mut node)
    };
    match outcome {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!(target: "pqm", "{name} failed: {e:#}");
            eprintln!("{name}: error: {e:#}");
            let bad_parameter = e.downcast_ref::<BadParameter>().is_some();
            std::process::ExitCode::from(if bad_parameter { 2 } else { 1 })
        }
    }
}

/// A managed node's life: each `configure` runs the node (its set-up is
/// the transition; a failed one goes back to unconfigured, logged), until
/// it is shut down or stopped; an error after its set-up ends the process.
fn run_managed(node: &mut RosNode, run: fn(&mut RosNode) -> Result<()>) -> Result<()> {
    use pqm_msgs::lifecycle_msgs::state;
    let lc = crate::runtime::lifecycle::Lifecycle::start(node)?;
    node.lifecycle = Some(Arc::clone(&lc));
    while lc.await_configure() {
        let outcome = run(node);
        let configuring = lc.state() == state::CONFIGURING;
        lc.returned();
        match outcome {
            Err(e) if configuring => {
                tracing::error!(target: "pqm", "configure failed: {e:#}");
            }
            Err(e) => return Err(e),
            Ok(()) => {}
        }
        lc.wait_settled();
    }
    // Let the last answer and event go out.
    lc.wait_settled();
    std::thread::sleep(Duration::from_millis(300));
    Ok(())
}
