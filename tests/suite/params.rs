//! Parameters: from files and overrides, served to `ros2 param`, bad ones refused.

use super::*;

#[test]
fn parameters_come_from_files_and_overrides_and_bad_ones_stop_start_up() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let params = d.join("p.yaml");
    std::fs::write(
        &params,
        "/**:\n  ros__parameters:\n    seed: 5\nfetch_sim:\n  ros__parameters:\n    episode_len: 7\n    max_episodes: 1\n    policy: zero\n    colour: blue\n",
    )
    .unwrap();
    let p = params.display().to_string();
    // The runner's own parameters reach every node too: pinned to one CPU.
    let cpu = *pqm_nodes::runtime::scheduling::allowed_cpus()
        .last()
        .unwrap();
    let affinity = format!("cpu_affinity:=[{cpu}]");
    let mut sim = Proc::start(
        SIM,
        63,
        d,
        "sim",
        &[
            "--params-file",
            &p,
            "-p",
            "max_episodes:=2",
            "-p",
            &affinity,
            "--log-level",
            "debug",
        ],
    );
    let status = sim.wait(Duration::from_secs(60));
    let log = sim.log();
    assert_eq!(status.map(|s| s.success()), Some(true), "{log}");
    assert!(log.contains("unknown parameter `colour`"), "{log}");
    // Each value with where it came from: file, `-p`, `/**` section.
    assert!(
        log.contains("parameter=\"episode_len\" value=7 source=\"") && log.contains("p.yaml\""),
        "{log}"
    );
    assert!(
        log.contains("parameter=\"max_episodes\" value=2 source=\"-p\""),
        "{log}"
    );
    assert!(log.contains("parameter=\"seed\" value=5 source="), "{log}");
    assert!(log.contains(&format!("cpus=[{cpu}]")), "{log}");
    assert_eq!(log.matches("episode finished").count(), 2, "{log}");
    assert!(log.contains("steps=7"), "{log}");
    // A bad value: start-up refused with the parameter and the allowed range.
    let mut bad = Proc::start(SIM, 63, d, "bad", &["-p", "rate_hz:=-5.0"]);
    let status = bad.wait(Duration::from_secs(30)).expect("exits");
    let log = bad.log();
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(
        log.contains("`rate_hz`") && log.contains("1..=1000"),
        "{log}"
    );
    // A CPU the process may not use: refused the same way.
    let mut off = Proc::start(SIM, 63, d, "off", &["-p", "cpu_affinity:=[1023]"]);
    let status = off.wait(Duration::from_secs(30)).expect("exits");
    let log = off.log();
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(
        log.contains("`cpu_affinity`") && log.contains("1023"),
        "{log}"
    );
    let mut missing = Proc::start(
        SIM,
        63,
        d,
        "missing",
        &["--params-file", "/nonexistent.yaml"],
    );
    let status = missing.wait(Duration::from_secs(30)).expect("exits");
    assert_eq!(status.code(), Some(2));
    assert!(
        missing.log().contains("/nonexistent.yaml"),
        "{}",
        missing.log()
    );
}

/// The parameter services, called as `ros2 param get/set` would: values
/// read back, a dynamic parameter changed, an out-of-range value and a
/// read-only parameter refused with the reason.
#[test]
fn parameters_are_served_and_read_only_or_bad_values_are_refused() {
    use ros2_client::rcl_interfaces::{
        GetParametersRequest, GetParametersResponse, SetParametersRequest, SetParametersResponse,
    };
    use ros2_client::{Name, Parameter, ParameterValue, ServiceMapping, ServiceTypeName};
    let dir = tempfile::tempdir().unwrap();
    let domain = domain_id();
    let _pqm = Proc::start(
        PQM,
        domain,
        dir.path(),
        "pqm",
        &[
            "-p",
            "hidden:=[32]",
            "-p",
            "aimer_hidden:=[32]",
            "-p",
            "random_eps:=0.3",
        ],
    );
    let mut peer = peer(domain);
    let qos = pqm_nodes::topics::reliable(1);
    let node = peer.ros2();
    let get = node
        .create_client::<GetParametersRequest, GetParametersResponse>(
            ServiceMapping::Enhanced,
            &Name::new("/pqm_node", "get_parameters").unwrap(),
            &ServiceTypeName::new("rcl_interfaces", "GetParameters"),
            qos.clone(),
            qos.clone(),
        )
        .unwrap();
    let set = node
        .create_client::<SetParametersRequest, SetParametersResponse>(
            ServiceMapping::Enhanced,
            &Name::new("/pqm_node", "set_parameters").unwrap(),
            &ServiceTypeName::new("rcl_interfaces", "SetParameters"),
            qos.clone(),
            qos,
        )
        .unwrap();
    let node = &*peer.ros2();
    fn call<T>(f: impl std::future::Future<Output = T>) -> T {
        smol::block_on(smol::future::or(f, async {
            smol::Timer::after(Duration::from_secs(20)).await;
            panic!("no answer from the parameter service within 20 s")
        }))
    }
    let read = |names: &[&str]| -> Vec<ParameterValue> {
        let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        call(async {
            get.wait_for_service(node).await;
            let id = get
                .async_send_request(GetParametersRequest { names })
                .await
                .unwrap();
            get.async_receive_response(id).await.unwrap()
        })
        .values
        .into_iter()
        .map(ParameterValue::from)
        .collect()
    };
    let write = |name: &str, value: ParameterValue| -> (bool, String) {
        let parameter = vec![Parameter {
            name: name.to_string(),
            value,
        }
        .into()];
        let r = call(async {
            set.wait_for_service(node).await;
            let id = set
                .async_send_request(SetParametersRequest { parameter })
                .await
                .unwrap();
            set.async_receive_response(id).await.unwrap()
        });
        (r.results[0].successful, r.results[0].reason.clone())
    };
    assert_eq!(
        read(&["random_eps", "hidden"]),
        [
            ParameterValue::Double(0.3),
            ParameterValue::IntegerArray(vec![32])
        ]
    );
    let (ok, why) = write("random_eps", ParameterValue::Double(0.1));
    assert!(ok, "{why}");
    assert_eq!(read(&["random_eps"]), [ParameterValue::Double(0.1)]);
    let (ok, why) = write("random_eps", ParameterValue::Double(5.0));
    assert!(!ok && why.contains("random_eps"), "{why}");
    let (ok, why) = write("hidden", ParameterValue::IntegerArray(vec![64]));
    assert!(!ok && why.contains("read-only"), "{why}");
    assert_eq!(read(&["random_eps"]), [ParameterValue::Double(0.1)]);
}
