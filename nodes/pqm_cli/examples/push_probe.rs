//! Diagnostic (docs/RESULTS.md, "Why PQM does not learn Push here"): for
//! fresh FetchPush episodes that a trained DDPG+HER run solves, what a PQM
//! run does from the same start: its aimer's target (object vs goal,
//! gripper vs object), `f(s0, h)` and `f(s0, s_T)` for DDPG's final state
//! `s_T`, its own greedy episode, the actor driven toward `s_T` (a real
//! reachable state with the object at the goal), `f` along DDPG's
//! trajectory, and the actor toward a gripper-only target 10 cm away.
//!
//! usage: push_probe PQM_RUN DDPG_RUN EPISODES
use anyhow::Result;
use pqm_core::checkpoint::load_tensors;
use pqm_core::continuous::assemble;
use pqm_core::Agent;
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel};
use pqm_envs::{Action, GoalEnv};
use rand::SeedableRng;
use std::path::Path;

fn dist(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f32>()
        .sqrt()
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let (pqm_run, ddpg_run, n) = (&args[1], &args[2], args[3].parse::<usize>()?);
    let task = FetchModel::parse("fetch-push")?;
    let model = pqm_nodes::serving::model::Model::load(Path::new(pqm_run), task, None)?;
    let pqm = model.agent();
    let cfg = pqm_core::continuous::trainer::read_run_config(Path::new(ddpg_run))?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let facts = pqm_nodes::serving::model::fetch_facts(FetchModel::Push, None);
    let mut ddpg = assemble(&cfg, &facts, &mut rng, &candle_core::Device::Cpu)?;
    let map = load_tensors(
        &Path::new(ddpg_run).join("model/weights.safetensors"),
        &candle_core::Device::Cpu,
    )?;
    ddpg.load_weights(&map).map_err(anyhow::Error::msg)?;
    let mut env = FetchEnv::new(task, &find_assets(None)?)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (mut ddpg_ok, mut pqm_ok, mut toward_ok, mut tried) = (0, 0, 0, 0);
    for ep in 0..n {
        let (s0, g) = env.reset(&mut rng);
        if env.is_success(&s0, &g) {
            continue;
        }
        let start = env.state();
        // DDPG rollout: the trajectory to a goal state.
        let mut s = s0.clone();
        let mut traj = vec![s.clone()];
        let mut reached = None;
        for t in 0..50 {
            let a = ddpg.act(0, &s, &g)?.concat();
            s = env.step(&Action::Continuous(a))?.state;
            traj.push(s.clone());
            if reached.is_none() && env.is_success(&s, &g) {
                reached = Some(t + 1);
            }
        }
        let final_ok = env.is_success(&s, &g);
        if !final_ok {
            continue;
        }
        tried += 1;
        ddpg_ok += 1;
        let s_goal = traj.last().unwrap().clone();
        // PQM greedy with its aimer.
        env.set_state(&start)?;
        let h0 = pqm.aim(&s0, &g)?;
        let f_h0 = pqm.estimate(&s0, &h0)?[0];
        let f_sg = pqm.estimate(&s0, &s_goal)?[0];
        let mut s = s0.clone();
        let mut min_grip_obj = f32::MAX;
        for _ in 0..50 {
            let a = pqm.act_task(0, &s, &g)?;
            s = env.step(&Action::Continuous(a))?.state;
            min_grip_obj = min_grip_obj.min(dist(&s[0..3], &s[3..6]));
        }
        let p_ok = env.is_success(&s, &g);
        pqm_ok += p_ok as usize;
        let p_moved = dist(&s[3..6], &s0[3..6]);
        // PQM actor toward DDPG's final state (fixed target).
        env.set_state(&start)?;
        let mut s = s0.clone();
        for _ in 0..50 {
            let a = pqm.act_toward(&s, &s_goal)?;
            s = env.step(&Action::Continuous(a))?.state;
        }
        let t_ok = env.is_success(&s, &g);
        toward_ok += t_ok as usize;
        let t_moved = dist(&s[3..6], &s0[3..6]);
        let t_grip = dist(&s[0..3], &s_goal[0..3]);
        // f along the DDPG trajectory toward its final state, and toward
        // the state 3 steps ahead.
        let fs: Vec<String> = (0..traj.len())
            .step_by(5)
            .map(|t| format!("{:.1}", pqm.estimate(&traj[t], &s_goal).unwrap()[0]))
            .collect();
        let f3: Vec<String> = (0..traj.len() - 3)
            .step_by(5)
            .map(|t| format!("{:.1}", pqm.estimate(&traj[t], &traj[t + 3]).unwrap()[0]))
            .collect();
        println!("    f(traj_t, s_goal) every 5: {fs:?}\n    f(traj_t, traj_t+3): {f3:?}");
        // Reach-like target: s0 with the gripper moved 10 cm (consistent rel).
        env.set_state(&start)?;
        let mut tgt = s0.clone();
        tgt[0] += 0.1;
        tgt[1] -= 0.05;
        for j in 0..3 {
            tgt[6 + j] = tgt[3 + j] - tgt[j];
        }
        let mut s = s0.clone();
        let f_reach = pqm.estimate(&s0, &tgt)?[0];
        for _ in 0..20 {
            let a = pqm.act_toward(&s, &tgt)?;
            s = env.step(&Action::Continuous(a))?.state;
        }
        println!("    reach-like target: f {f_reach:.1}, gripper miss after 20 steps {:.3} (start {:.3}); toward-s_goal gripper miss {t_grip:.3}", dist(&s[0..3], &tgt[0..3]), dist(&s0[0..3], &tgt[0..3]));
        // Toward intermediate DDPG states: do the first 10 steps of the
        // DDPG trajectory get tracked?
        println!(
            "ep {ep}: goal_dist {:.3} ddpg_reach {:?} | h: |h_obj-g| {:.3} |h_grip-h_obj| {:.3} |h_grip-s0_grip| {:.3} f(s0,h) {:.2} f(s0,s_goal) {:.2} | pqm ok {p_ok} puck moved {p_moved:.3} min grip-obj {min_grip_obj:.3} | toward s_goal ok {t_ok} moved {t_moved:.3} final |obj-g| {:.3}",
            dist(&s0[3..6], &g), reached,
            dist(&h0[3..6], &g), dist(&h0[0..3], &h0[3..6]), dist(&h0[0..3], &s0[0..3]),
            f_h0, f_sg, dist(&s[3..6], &g)
        );
    }
    println!(
        "episodes tried {tried}: ddpg {ddpg_ok}, pqm {pqm_ok}, pqm toward ddpg final {toward_ok}"
    );
    Ok(())
}
