//! Where and how a node's threads run: `cpu_affinity` (the CPUs it may
//! use) and `thread_priority` (`SCHED_FIFO` at that priority), the two
//! real-time settings of ros2_control's controller manager, for every node.
//! Applied once at start-up, before the DDS participant starts its
//! threads, so that every thread of the node (RustDDS's event loop, the
//! spinner, the control loop) inherits them.
//!
//! On a small machine the control path's nodes (`fetch_sim`, `pqm_node`,
//! the aimers) on one CPU hand a sample from thread to thread on that CPU
//! instead of waking another one, which is what most of a DDS hop costs
//! there (docs/BENCHMARKS.md, "CPU affinity"); the trainer then keeps the
//! other CPUs to itself.

use crate::runtime::params::{ParamSpec, Params, Range};
use anyhow::{bail, Result};

crate::declare_params! {
    /// The scheduling parameters every node declares.
    pub struct SchedulingParams {
        /// CPUs (as numbered by the OS) every thread of the node may run
        /// on; [] = any CPU. The control path's nodes on one CPU and the
        /// trainer on the others keep a control step's DDS hops on one CPU
        cpu_affinity: Vec<usize> = Vec::new(), Range::Int(0, 1023);
        /// 0 = the OS's default time-sharing; 1..99 = real-time SCHED_FIFO
        /// at this priority for every thread of the node (needs
        /// CAP_SYS_NICE or an rtprio limit; without it the node warns and
        /// runs at the default)
        thread_priority: u32 = 0u32, Range::Int(0, 99);
    }
}

/// The declarations of [`SchedulingParams`].
pub fn params() -> Vec<ParamSpec> {
    SchedulingParams::specs()
}

/// What [`apply`] did, for the start-up log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Applied {
    pub cpus: Vec<usize>,
    pub fifo_priority: Option<i32>,
    /// Why a requested priority could not be set.
    pub warning: Option<String>,
}

/// Applies `cpu_affinity` and `thread_priority` to the calling thread,
/// which the threads it starts afterwards inherit. A CPU that this process
/// may not use stops start-up (naming the parameter and the CPUs it may
/// use); a refused priority is a warning, as in ros2_control.
pub fn apply(params: &Params) -> Result<Applied> {
    let SchedulingParams {
        cpu_affinity: cpus,
        thread_priority,
    } = SchedulingParams::read(params);
    let priority = thread_priority as i32;
    let mut applied = Applied {
        cpus: Vec::new(),
        fifo_priority: None,
        warning: None,
    };
    if !cpus.is_empty() {
        pin_current_thread(&cpus)?;
        applied.cpus = cpus;
    }
    if priority > 0 {
        match set_fifo(priority) {
            Ok(()) => applied.fifo_priority = Some(priority),
            Err(e) => {
                applied.warning = Some(format!(
                    "parameter `thread_priority` = {priority}: cannot switch to SCHED_FIFO ({e}); running with the default scheduling"
                ))
            }
        }
    }
    Ok(applied)
}

/// The CPUs the calling thread may run on now (its affinity mask).
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; the call fills it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

fn set_affinity(cpus: &[usize]) -> std::io::Result<()> {
    // SAFETY: the set is built with the libc macros and passed with its size.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in cpus {
            libc::CPU_SET(c, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Pins the calling thread (and the threads and processes it starts
/// afterwards) to `cpus`. Any CPU of the machine that the process's cpuset
/// grants may be asked for, also outside the mask it inherited (a node
/// started by a pinned launcher may move to another CPU); a CPU the kernel
/// does not grant (absent, offline, outside the cpuset) is an error naming
/// it, and the thread keeps its previous CPUs.
pub fn pin_current_thread(cpus: &[usize]) -> Result<()> {
    pin_current_thread_for("cpu_affinity", cpus)
}

/// [`pin_current_thread`] for the CPUs of parameter `param` (named in
/// the errors).
pub fn pin_current_thread_for(param: &str, cpus: &[usize]) -> Result<()> {
    let max = libc::CPU_SETSIZE as usize;
    if let Some(bad) = cpus.iter().find(|&&c| c >= max) {
        bail!("parameter `{param}` = {cpus:?} is not allowed: CPU {bad} is beyond the {max} CPUs the OS can address");
    }
    let before = allowed_cpus();
    if let Err(e) = set_affinity(cpus) {
        bail!(
            "parameter `{param}` = {cpus:?} is not allowed: the OS refused it ({e}); none of these CPUs is one this process may use"
        );
    }
    // The kernel silently drops the CPUs outside the cpuset: read back.
    let granted = allowed_cpus();
    if let Some(bad) = cpus.iter().find(|c| !granted.contains(c)) {
        let _ = set_affinity(&before);
        bail!(
            "parameter `{param}` = {cpus:?} is not allowed: CPU {bad} is not one this process may use (granted of those: {granted:?})"
        );
    }
    Ok(())
}

/// Makes the calling thread a background one: `SCHED_IDLE` (not the
/// node's SCHED_FIFO, which threads inherit), which the threads it starts
/// afterwards inherit too, so that on a shared CPU every other thread of
/// normal priority preempts it at once on waking up (nice 10 was not
/// enough: the aimer waited up to a time slice, docs/BENCHMARKS.md).
/// Lowering needs no privilege; a failure leaves the thread as it was.
pub fn run_in_background() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain system call on the calling thread with a valid param.
    let _ = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
}

fn set_fifo(priority: i32) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: plain system call on the calling thread with a valid param.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::params::ParamSources;

    /// The calling thread's scheduling policy and priority.
    fn current_policy() -> (i32, i32) {
        // SAFETY: plain system calls on the calling thread.
        unsafe {
            let policy = libc::sched_getscheduler(0);
            let mut param: libc::sched_param = std::mem::zeroed();
            libc::sched_getparam(0, &mut param);
            (policy, param.sched_priority)
        }
    }

    fn resolve(
        overrides: &[(&str, &str)],
    ) -> std::result::Result<Params, crate::runtime::params::ParamError> {
        let overrides: Vec<(String, String)> = overrides
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        Params::resolve(
            &params(),
            "/t",
            &ParamSources {
                files: &[],
                overrides: &overrides,
            },
        )
        .map(|(p, _)| p)
    }

    #[test]
    fn an_affinity_pins_the_thread_and_the_threads_it_starts() {
        let cpu = *allowed_cpus().last().expect("some CPU");
        let value = format!("[{cpu}]");
        let p = resolve(&[("cpu_affinity", &value)]).unwrap();
        // A thread of its own, so the test runner's threads keep their CPUs.
        let (mine, child) = std::thread::spawn(move || {
            let applied = apply(&p).unwrap();
            assert_eq!(applied.cpus, vec![cpu]);
            let child = std::thread::spawn(allowed_cpus).join().unwrap();
            (allowed_cpus(), child)
        })
        .join()
        .unwrap();
        assert_eq!(mine, vec![cpu]);
        assert_eq!(child, vec![cpu], "a thread started afterwards inherits it");
    }

    #[test]
    fn a_pinned_thread_may_still_be_moved_to_another_cpu_of_the_machine() {
        // A launcher pinned to one CPU (the benchmark's control CPU) starts
        // a node asking for another (the aimer's): the inherited mask is
        // not what the node may use.
        let all = allowed_cpus();
        if all.len() < 2 {
            return;
        }
        let (first, last) = (all[0], *all.last().unwrap());
        let p = resolve(&[("cpu_affinity", &format!("[{first}]"))]).unwrap();
        let (applied, now) = std::thread::spawn(move || {
            pin_current_thread(&[last]).unwrap();
            let applied = apply(&p).unwrap();
            (applied, allowed_cpus())
        })
        .join()
        .unwrap();
        assert_eq!(applied.cpus, vec![first]);
        assert_eq!(now, vec![first]);
    }

    #[test]
    fn a_cpu_the_process_may_not_use_stops_start_up_naming_the_parameter() {
        let p = resolve(&[("cpu_affinity", "[1023]")]).unwrap();
        if allowed_cpus().contains(&1023) {
            return;
        }
        let e = refused(p);
        assert!(e.contains("`cpu_affinity`") && e.contains("1023"), "{e}");
        // One CPU of the machine with one it lacks: the lacking one is named.
        let own = *allowed_cpus().first().unwrap();
        let e = refused(resolve(&[("cpu_affinity", &format!("[{own},1023]"))]).unwrap());
        assert!(e.contains("CPU 1023"), "{e}");
        let e = resolve(&[("thread_priority", "120")])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`thread_priority`") && e.contains("0..=99"),
            "{e}"
        );
    }

    /// `apply`'s error on a thread of its own, checking that the refused
    /// affinity left that thread's CPUs as they were.
    fn refused(p: Params) -> String {
        std::thread::spawn(move || {
            let before = allowed_cpus();
            let e = apply(&p).unwrap_err().to_string();
            assert_eq!(
                before,
                allowed_cpus(),
                "a refused affinity leaves the CPUs as they were"
            );
            e
        })
        .join()
        .unwrap()
    }

    #[test]
    fn a_priority_switches_to_fifo_or_warns_and_keeps_the_default() {
        let p = resolve(&[("thread_priority", "10")]).unwrap();
        let (applied, policy) = std::thread::spawn(move || {
            let applied = apply(&p).unwrap();
            (applied, current_policy())
        })
        .join()
        .unwrap();
        match applied.fifo_priority {
            Some(10) => assert_eq!(policy, (libc::SCHED_FIFO, 10)),
            _ => {
                let w = applied.warning.expect("a refused priority says why");
                assert!(w.contains("`thread_priority`"), "{w}");
                assert_eq!(policy.0, libc::SCHED_OTHER);
            }
        }
        // The default changes nothing.
        let p = resolve(&[]).unwrap();
        let applied = std::thread::spawn(move || apply(&p).unwrap())
            .join()
            .unwrap();
        assert_eq!(
            applied,
            Applied {
                cpus: vec![],
                fifo_priority: None,
                warning: None
            }
        );
    }
}
