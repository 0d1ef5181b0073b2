//! The suite across two hosts: two network namespaces joined by a veth
//! pair stand for two machines on one link. fetch_sim, pqm_node and
//! aimer_node run on host A, trainer_node on host B; they find each other
//! by DDS discovery over that link (multicast SPDP, no loopback between
//! them), every transition published on A is received on B, and the
//! trainer's weights are swapped into pqm_node on A.
//!
//! Making namespaces needs root (CAP_NET_ADMIN) and `ip`; where they cannot
//! be made the test says so and passes without running the suite.

mod common;

use common::*;
use std::process::Command;
use std::time::Duration;

/// Two network namespaces and the veth pair between them, removed on drop.
struct Hosts {
    a: String,
    b: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl Hosts {
    /// Hosts `A` (10.231.N.1) and `B` (10.231.N.2) on one link, with a
    /// multicast route each (DDS discovery).
    fn make(tag: u8) -> Result<Self, String> {
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            return Err("not root: network namespaces need CAP_NET_ADMIN".into());
        }
        let pid = std::process::id();
        let hosts = Self {
            a: format!("pqm-a-{pid}"),
            b: format!("pqm-b-{pid}"),
        };
        ip(&["netns", "add", &hosts.a])?;
        ip(&["netns", "add", &hosts.b])?;
        let (va, vb) = (format!("pqma{pid}"), format!("pqmb{pid}"));
        let (va, vb) = (&va[..va.len().min(15)], &vb[..vb.len().min(15)]);
        ip(&[
            "link", "add", va, "netns", &hosts.a, "type", "veth", "peer", "name", vb, "netns",
            &hosts.b,
        ])?;
        for (ns, dev, addr) in [(&hosts.a, va, 1), (&hosts.b, vb, 2)] {
            ip(&[
                "-n",
                ns,
                "addr",
                "add",
                &format!("10.231.{tag}.{addr}/24"),
                "dev",
                dev,
            ])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "route", "add", "224.0.0.0/4", "dev", dev])?;
        }
        Ok(hosts)
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        // Deleting a namespace removes its end of the veth pair, and so both.
        let _ = ip(&["netns", "del", &self.a]);
        let _ = ip(&["netns", "del", &self.b]);
    }
}

#[test]
fn the_suite_trains_across_two_hosts_joined_by_a_link() {
    let hosts = match Hosts::make(7) {
        Ok(h) => h,
        Err(why) => {
            eprintln!("SKIPPED the_suite_trains_across_two_hosts_joined_by_a_link: {why}");
            return;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let ckpt = format!("checkpoint_dir:={}", d.join("trainer").display());
    let mut trainer_args = TINY.to_vec();
    trainer_args.extend(["-p", ckpt.as_str(), "-p", "publish_period_s:=0.5"]);
    let mut trainer = Proc::start_in_netns(&hosts.b, TRAINER, domain, d, "trainer", &trainer_args);
    let mut pqm = Proc::start_in_netns(&hosts.a, PQM, domain, d, "pqm", &TINY);
    let mut aimer_args = TINY.to_vec();
    aimer_args.extend(["-p", "task:=reach"]);
    let mut aimer = Proc::start_in_netns(&hosts.a, AIMER, domain, d, "aimer", &aimer_args);
    std::thread::sleep(Duration::from_secs(3));
    let sim_args = [
        "-p",
        "mode:=training",
        "-p",
        "clock_mode:=lockstep",
        "-p",
        "max_episodes:=30",
        "-p",
        "test_every:=0",
    ];
    let mut sim = Proc::start_in_netns(&hosts.a, SIM, domain, d, "sim", &sim_args);
    let status = sim.wait(Duration::from_secs(300));
    assert_eq!(status.map(|s| s.success()), Some(true), "{}", sim.log());
    std::thread::sleep(Duration::from_secs(3));
    for p in [&mut trainer, &mut pqm, &mut aimer] {
        assert_eq!(p.stop().map(|s| s.success()), Some(true), "{}", p.log());
    }
    let (sim_log, trainer_log, pqm_log) = (sim.log(), trainer.log(), pqm.log());
    assert!(sim_log.contains("transitions_published=30"), "{sim_log}");
    assert!(
        trainer_log.contains("received=30") && trainer_log.contains("lost=0"),
        "{trainer_log}"
    );
    let swaps = pqm_log.matches("weights swapped").count();
    assert!(
        swaps >= 1,
        "pqm_node on host A swapped in no weights from host B\n{pqm_log}"
    );
    eprintln!("two hosts: 30 transitions A -> B, {swaps} weights versions B -> A");
}
