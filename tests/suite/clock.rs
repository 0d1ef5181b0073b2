//! `use_sim_time`: simulated or wall time on every stamp.

use super::*;

/// `use_sim_time` chooses the time base of every stamp: on (the default),
/// states and `/diagnostics` carry fetch_sim's running simulated time (the
/// same as `/clock`); off, wall time, while `/clock` still carries the
/// simulated time.
#[test]
fn use_sim_time_picks_simulated_or_wall_time_for_every_stamp() {
    use pqm_msgs::diagnostic_msgs::DiagnosticArray;
    use pqm_msgs::msg::State;
    use pqm_msgs::rosgraph_msgs::Clock;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for sim_time in [true, false] {
        let domain = domain_id();
        let mut peer = peer(domain);
        let states = peer
            .subscription::<State>(&pqm_nodes::topics::STATE)
            .unwrap();
        let clock = peer
            .subscription::<Clock>(&pqm_nodes::topics::CLOCK)
            .unwrap();
        let diag = peer
            .subscription::<DiagnosticArray>(&pqm_nodes::topics::DIAGNOSTICS)
            .unwrap();
        let flag = format!("use_sim_time:={sim_time}");
        let label = format!("sim_{sim_time}");
        let args = [
            "-p",
            "mode:=serve",
            "-p",
            "clock_mode:=realtime",
            "-p",
            flag.as_str(),
        ];
        let mut sim = Proc::start(SIM, domain, d, &label, &args);
        let (mut state_stamps, mut clocks, mut diag_stamps) = (Vec::new(), Vec::new(), Vec::new());
        let deadline = Instant::now() + Duration::from_secs(30);
        while Instant::now() < deadline && (state_stamps.len() < 20 || diag_stamps.len() < 2) {
            while let Ok(Some((s, _))) = states.take() {
                state_stamps.push(s.header.stamp.as_nanos());
            }
            while let Ok(Some((c, _))) = clock.take() {
                clocks.push(c.clock.as_nanos());
            }
            while let Ok(Some((a, _))) = diag.take() {
                if a.status.iter().any(|s| s.name == "fetch_sim") {
                    diag_stamps.push(a.header.stamp.as_nanos());
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        sim.stop();
        assert!(
            state_stamps.len() >= 20 && diag_stamps.len() >= 2 && !clocks.is_empty(),
            "use_sim_time {sim_time}: {} states, {} diagnostics, {} clocks\n{}",
            state_stamps.len(),
            diag_stamps.len(),
            clocks.len(),
            sim.log()
        );
        let now = pqm_msgs::builtin_interfaces::Time::now().as_nanos();
        let wall = |t: u64| now.abs_diff(t) < 60_000_000_000;
        // Simulated time: seconds since start-up, far from the wall clock.
        let simulated = |t: u64| t < 3_600_000_000_000;
        assert!(clocks.iter().all(|&t| simulated(t)), "{clocks:?}");
        let expect: &dyn Fn(u64) -> bool = if sim_time { &simulated } else { &wall };
        assert!(
            state_stamps.iter().chain(&diag_stamps).all(|&t| expect(t)),
            "use_sim_time {sim_time}: states {state_stamps:?}, diagnostics {diag_stamps:?}"
        );
        if sim_time {
            // The states' stamps are /clock times.
            assert!(state_stamps.iter().any(|t| clocks.contains(t)));
        }
    }
}
