//! The nodes open no socket beyond DDS's.

use super::*;

/// The UDP and TCP ports a process holds: (protocol, port).
fn sockets_of(pid: u32) -> Vec<(String, u16)> {
    let inodes: BTreeSet<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
        .filter_map(|t| {
            let t = t.to_string_lossy();
            Some(t.strip_prefix("socket:[")?.strip_suffix(']')?.to_string())
        })
        .collect();
    let mut out = Vec::new();
    for proto in ["udp", "udp6", "tcp", "tcp6"] {
        let table = std::fs::read_to_string(format!("/proc/net/{proto}")).unwrap_or_default();
        for line in table.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() > 9 && inodes.contains(f[9]) {
                let port = u16::from_str_radix(f[1].rsplit(':').next().unwrap(), 16).unwrap();
                out.push((proto.to_string(), port));
            }
        }
    }
    out
}

/// No node opens a port beyond DDS's own: no TCP at all; UDP on the
/// domain's RTPS ports (7400 + 250 x domain + offsets) and RustDDS's
/// unbound send sockets (ephemeral ports).
#[test]
fn nodes_open_no_port_beyond_dds() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let mut nodes = vec![
        Proc::start(AIMER, domain, d, "aimer", &TINY),
        Proc::start(PQM, domain, d, "pqm", &TINY),
        tiny_trainer(domain, d, &[]),
        Proc::start(SIM, domain, d, "sim", &["-p", "policy:=zero"]),
    ];
    std::thread::sleep(Duration::from_secs(3));
    let rtps = 7400 + 250 * domain..7400 + 250 * (domain + 1);
    let (lo, hi): (u16, u16) = {
        let r = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range").unwrap();
        let v: Vec<u16> = r.split_whitespace().map(|x| x.parse().unwrap()).collect();
        (v[0], v[1])
    };
    for n in &mut nodes {
        assert!(n.alive(), "{} died:\n{}", n.name, n.tail(20));
        let socks = sockets_of(n.child.id());
        assert!(!socks.is_empty(), "{}: no sockets seen", n.name);
        let tcp: Vec<_> = socks.iter().filter(|(p, _)| p.starts_with("tcp")).collect();
        assert!(tcp.is_empty(), "{} opened TCP: {tcp:?}", n.name);
        let others: Vec<u16> = socks
            .iter()
            .map(|(_, port)| *port)
            .filter(|port| !rtps.contains(port))
            .collect();
        assert!(
            others.len() <= 2 && others.iter().all(|p| (lo..=hi).contains(p)),
            "{}: UDP ports outside the RTPS range of domain {domain} ({rtps:?}): {others:?}",
            n.name
        );
        eprintln!(
            "{}: UDP {:?} (RTPS range {rtps:?}, ephemeral send sockets {others:?})",
            n.name,
            socks.iter().map(|s| s.1).collect::<Vec<_>>()
        );
    }
}
