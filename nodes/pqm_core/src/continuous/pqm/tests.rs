//! Hand-computed losses and the transfer and multi-task behaviour of the continuous PQM.

use super::*;
use crate::replay::ReplayShape;
use rand::SeedableRng;

fn set(net: &Mlp, values: &[&[f32]]) {
    for (v, d) in net.vars().iter().zip(values) {
        v.set(&Tensor::from_slice(d, v.dims(), v.device()).unwrap())
            .unwrap();
    }
}

fn sp(x: f64) -> f64 {
    (1.0 + x.exp()).ln()
}

/// The tiny agent's critic as it is now, `f(s, t, a) = softplus(w . (s, t, a) + b)`.
fn linear_critic(agent: &ContinuousPqm) -> impl Fn(f64, f64, f64) -> f64 {
    let v = |i: usize| -> Vec<f64> {
        agent.critic.vars()[i]
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
            .into_iter()
            .map(f64::from)
            .collect()
    };
    let (w, b) = (v(0), v(1));
    move |s, t, a| sp(w[0] * s + w[1] * t + w[2] * a + b[0])
}

/// 1-d states, 1-d actions, linear nets: hand-computed losses.
fn tiny(batch: usize) -> (ContinuousPqm, ReplayBuffer) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let config = ContinuousPqmConfig {
        hidden: vec![],
        aimer_hidden: vec![],
        aimer_target_weight: 0.0,
        batch_size: batch,
        ..Default::default()
    };
    let agent = ContinuousPqm::new(1, 1, vec![0], config, &mut rng, &Device::Cpu).unwrap();
    // critic f = softplus(s + 2 t + 0.5 a); actor pre = t - s; aimer h = 0.5 s + g.
    for net in [&agent.critic, &agent.critic_target] {
        set(net, &[&[1.0, 2.0, 0.5], &[0.0]]);
    }
    for net in [&agent.actor, &agent.actor_target] {
        set(net, &[&[-1.0, 1.0], &[0.0]]);
    }
    set(&agent.aimers[0].net, &[&[0.5, 1.0], &[0.0]]);
    let shape = ReplayShape {
        state_dim: 1,
        action_dim: 1,
        goal_dim: 1,
        episode_len: 2,
    };
    let mut buffer = ReplayBuffer::new(shape, 100, 4.0, vec![0]);
    buffer.push(&Episode {
        states: vec![0.0, 0.5, 1.0],
        actions: vec![0.25, -0.5],
        goal: vec![2.0],
    });
    (agent, buffer)
}

#[test]
fn critic_and_actor_losses_match_hand_computation() {
    let (mut agent, buffer) = tiny(6);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut probe = rng.clone();
    let mut mb = MetricBatch::default();
    buffer.sample_metric(6, OtherTargets::Random, &mut probe, &mut mb);
    let f = |s: f64, t: f64, a: f64| sp(s + 2.0 * t + 0.5 * a);
    let (mut critic, mut actor) = (0.0, 0.0);
    for i in 0..6 {
        let (s, a, n, t) = (
            mb.states[i] as f64,
            mb.actions[i] as f64,
            mb.next_states[i] as f64,
            mb.targets[i] as f64,
        );
        let rest = if n == t { 0.0 } else { f(n, t, (t - n).tanh()) };
        critic += ((f(s, n, a) - 1.0).powi(2) + (f(s, t, a) - 1.0 - rest).powi(2)) / 6.0;
    }
    // `estimate` is f(s, s', a(s, s')) with the actor's action.
    let estimates = agent.estimate(&mb.states, &mb.targets).unwrap();
    for ((&s, &t), &e) in mb.states.iter().zip(&mb.targets).zip(&estimates) {
        let (s, t) = (f64::from(s), f64::from(t));
        assert!((f64::from(e) - f(s, t, (t - s).tanh())).abs() < 1e-5);
        actor += (t - s).powi(2) / 6.0;
    }
    let (c, a) = agent.metric_step(0, &buffer, &mut rng).unwrap();
    assert!((f64::from(c) - critic).abs() < 1e-4, "{c} vs {critic}");
    // The actor loss uses the critic after its Adam step (actor unchanged then):
    // mean f_new(s, t, tanh(t - s)) + mean (t - s)^2.
    let f_new = linear_critic(&agent);
    for i in 0..6 {
        let (s, t) = (mb.states[i] as f64, mb.targets[i] as f64);
        actor += f_new(s, t, (t - s).tanh()) / 6.0;
    }
    assert!((f64::from(a) - actor).abs() < 1e-4, "{a} vs {actor}");
}

#[test]
fn parallel_updates_learn_the_same_critic_and_an_actor_through_the_critic_the_step_found() {
    let (mut sequential, buffer) = tiny(6);
    let (mut parallel, _) = tiny(6);
    parallel.config.parallel_updates = true;
    let (mut r_seq, mut r_par) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
    let mut probe = r_par.clone();
    let mut mb = MetricBatch::default();
    buffer.sample_metric(6, OtherTargets::Random, &mut probe, &mut mb);
    let seq = sequential.train_task_step(0, &buffer, &mut r_seq).unwrap();
    let par = parallel.train_task_step(0, &buffer, &mut r_par).unwrap();
    assert_eq!(r_seq, r_par, "the same draws in the same order");
    // The critic's update reads nothing the actor's or aimer's writes.
    assert_eq!(seq.value.to_bits(), par.value.to_bits());
    assert_eq!(sequential.critic.snapshot(), parallel.critic.snapshot());
    assert_eq!(
        parallel.critic_opt.steps(),
        1,
        "the critic's optimiser came back"
    );
    // The actor learnt through the critic as the step found it:
    // mean f_old(s, t, tanh(t - s)) + mean (t - s)^2.
    let f_old = |s: f64, t: f64, a: f64| sp(s + 2.0 * t + 0.5 * a);
    let expected: f64 = (0..6)
        .map(|i| {
            let (s, t) = (f64::from(mb.states[i]), f64::from(mb.targets[i]));
            (f_old(s, t, (t - s).tanh()) + (t - s).powi(2)) / 6.0
        })
        .sum();
    assert!(
        (f64::from(par.actor) - expected).abs() < 1e-4,
        "{} vs {expected}",
        par.actor
    );
    assert!(
        (seq.actor - par.actor).abs() > 1e-6,
        "the sequential actor read the updated critic"
    );
    // Within a cycle the critic reads only the target networks: the next
    // step, from the restored critic and optimiser, keeps them equal.
    let again = parallel.train_task_step(0, &buffer, &mut r_par).unwrap();
    let again_seq = sequential.train_task_step(0, &buffer, &mut r_seq).unwrap();
    assert_eq!(again.value.to_bits(), again_seq.value.to_bits());
    assert_eq!(parallel.critic_opt.steps(), 2);
    assert_eq!(sequential.critic.snapshot(), parallel.critic.snapshot());
}

#[test]
fn critic_loss_includes_the_bellman_term_on_aimer_targets() {
    let (mut agent, buffer) = tiny(6);
    agent.config.aimer_target_weight = 0.5;
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut probe = rng.clone();
    let (mut mb, mut gb) = (MetricBatch::default(), GoalBatch::default());
    buffer.sample_metric(6, OtherTargets::Random, &mut probe, &mut mb);
    buffer.sample_goal(6, &mut probe, &mut gb);
    let f = |s: f64, t: f64, a: f64| sp(s + 2.0 * t + 0.5 * a);
    let mut expected = 0.0;
    for i in 0..6 {
        let (s, a, n, t) = (
            mb.states[i] as f64,
            mb.actions[i] as f64,
            mb.next_states[i] as f64,
            mb.targets[i] as f64,
        );
        let rest = if n == t { 0.0 } else { f(n, t, (t - n).tanh()) };
        expected += ((f(s, n, a) - 1.0).powi(2) + (f(s, t, a) - 1.0 - rest).powi(2)) / 6.0;
    }
    for i in 0..6 {
        let (s, a, n, g) = (
            gb.states[i] as f64,
            gb.actions[i] as f64,
            gb.next_states[i] as f64,
            gb.goals[i] as f64,
        );
        let h = 0.5 * s + g; // the aimer's target, never reached exactly
        let y = 1.0 + f(n, h, (h - n).tanh());
        expected += 0.5 * (f(s, h, a) - y).powi(2) / 6.0;
    }
    let aimer_before = agent.aimers[0].net.snapshot();
    let (c, _) = agent.metric_step(0, &buffer, &mut rng).unwrap();
    assert!((f64::from(c) - expected).abs() < 1e-4, "{c} vs {expected}");
    assert_eq!(
        aimer_before,
        agent.aimers[0].net.snapshot(),
        "the aimer is frozen here"
    );
}

#[test]
fn the_actor_can_also_be_trained_toward_the_aimers_targets() {
    let (mut agent, buffer) = tiny(6);
    agent.config.actor_aimer_weight = 2.0;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut probe = rng.clone();
    let (mut mb, mut gb) = (MetricBatch::default(), GoalBatch::default());
    buffer.sample_metric(6, OtherTargets::Random, &mut probe, &mut mb);
    buffer.sample_goal(6, &mut probe, &mut gb);
    let aimer_before = agent.aimers[0].net.snapshot();
    let (_, a) = agent.metric_step(0, &buffer, &mut rng).unwrap();
    // The actor's loss is taken with the critic after its step.
    let critic = linear_critic(&agent);
    let f_new = |s: f64, t: f64| {
        let a = (t - s).tanh(); // actor pre = t - s
        critic(s, t, a) + (t - s).powi(2)
    };
    let on_data: f64 = (0..6)
        .map(|i| f_new(mb.states[i] as f64, mb.targets[i] as f64) / 6.0)
        .sum();
    let on_aimer: f64 = (0..6)
        .map(|i| {
            let (s, g) = (gb.states[i] as f64, gb.goals[i] as f64);
            f_new(s, 0.5 * s + g) / 6.0 // h(s, g) = 0.5 s + g
        })
        .sum();
    let expected = on_data + 2.0 * on_aimer;
    assert!((f64::from(a) - expected).abs() < 1e-4, "{a} vs {expected}");
    assert!(on_aimer > 1e-3, "the aimer's part must count");
    assert_eq!(aimer_before, agent.aimers[0].net.snapshot(), "aimer frozen");
}

#[test]
fn transfer_takes_metric_actor_and_normalisers_and_keeps_the_fresh_aimer() {
    let (source, _) = tiny(4);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut fresh =
        ContinuousPqm::new(1, 1, vec![0], source.config.clone(), &mut rng, &Device::Cpu).unwrap();
    let aimer_before = fresh.aimers[0].net.snapshot();
    assert_ne!(fresh.critic.snapshot(), source.critic.snapshot());
    let map: TensorMap = source.weights().unwrap().into_iter().collect();
    fresh.load_metric(&map).unwrap();
    for (a, b) in [
        (&fresh.critic, &source.critic),
        (&fresh.actor, &source.actor),
        (&fresh.critic_target, &source.critic_target),
        (&fresh.actor_target, &source.actor_target),
    ] {
        assert_eq!(a.snapshot(), b.snapshot());
    }
    assert_eq!(
        fresh.aimers[0].net.snapshot(),
        aimer_before,
        "the aimer stays fresh"
    );
    // Networks of another size are refused and nothing changes.
    let mut other = ContinuousPqm::new(
        1,
        1,
        vec![0],
        ContinuousPqmConfig {
            hidden: vec![3],
            ..source.config.clone()
        },
        &mut rng,
        &Device::Cpu,
    )
    .unwrap();
    let before = other.critic.snapshot();
    assert!(other.load_metric(&map).is_err());
    assert_eq!(other.critic.snapshot(), before);
}

/// The tiny agent's aimer loss over `gb` by hand: `h(s, g) = 0.5 s + g`
/// (normalisers are the identity before any update), lambda1 500,
/// lambda2 50 over a validity box of `sigmas`, and the anchor with weight
/// `anchor_w`.
fn expected_aimer_loss(gb: &GoalBatch, anchor_w: f64, sigmas: f64) -> f64 {
    let n = gb.goals.len();
    (0..n)
        .map(|i| {
            let (s, g) = (gb.states[i] as f64, gb.goals[i] as f64);
            let h = 0.5 * s + g;
            let f = sp(s + 2.0 * h + 0.5 * (h - s).tanh());
            let d = ((h - g).powi(2) + 1e-8).sqrt();
            let v = (h.abs() - sigmas).max(0.0).powi(2);
            let anchor = f64::from(gb.goal_from_state[i]) * (h - gb.goal_states[i] as f64).powi(2);
            (f + 500.0 * d + 50.0 * v + anchor_w * anchor) / n as f64
        })
        .sum()
}

#[test]
fn aimer_loss_matches_hand_computation_and_leaves_critic_and_actor_alone() {
    let (mut agent, buffer) = tiny(5);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut probe = rng.clone();
    let mut gb = GoalBatch::default();
    buffer.sample_goal(5, &mut probe, &mut gb);
    let expected = expected_aimer_loss(&gb, 0.0, 3.0);
    // h(s, g) = 0.5 s + g in raw units (identity normalisers); DDPG has no aimer.
    let h = ContinuousAgent::aim(&agent, &[0.5], &[2.0])
        .unwrap()
        .expect("PQM has an aimer");
    assert!((h[0] - 2.25).abs() < 1e-6, "{h:?}");
    let frozen = (agent.critic.snapshot(), agent.actor.snapshot());
    let aimer_before = agent.aimers[0].net.snapshot();
    let loss = agent.aimer_step(0, &buffer, &mut rng).unwrap();
    assert!(
        (f64::from(loss) - expected).abs() < 1e-3 * expected.max(1.0),
        "{loss} vs {expected}"
    );
    assert_ne!(
        aimer_before,
        agent.aimers[0].net.snapshot(),
        "the aimer step trains the aimer"
    );
    assert_eq!(
        frozen,
        (agent.critic.snapshot(), agent.actor.snapshot()),
        "the aimer step must not move critic or actor"
    );
}

/// On a frozen metric with `new_task_critic_lr`, a step moves the critic
/// exactly as the full metric step's critic part does at that rate (same
/// batch, same loss), its target follows at the cycle's end, and the actor,
/// its target and the state normaliser stay.
#[test]
fn a_frozen_metric_can_let_its_critic_alone_learn_on() {
    let rate = 0.01;
    let (mut frozen, buffer) = tiny(5);
    frozen.config.new_task_critic_lr = rate;
    ContinuousAgent::freeze_metric(&mut frozen).unwrap();
    let (mut full, _) = tiny(5);
    let adam = AdamConfig {
        lr: rate,
        ..full.config.adam
    };
    full.critic_opt = Adam::new(full.critic.vars(), adam).unwrap();
    let kept = |a: &ContinuousPqm| {
        (
            a.actor.snapshot(),
            a.actor_target.snapshot(),
            a.state_norm.clone(),
        )
    };
    let (before, critic_before) = (kept(&frozen), frozen.critic.snapshot());
    let target_before = frozen.critic_target.snapshot();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let losses = frozen.train_step(0, &buffer, &mut rng).unwrap();
    let (value, _) = full
        .metric_step(0, &buffer, &mut ChaCha8Rng::seed_from_u64(7))
        .unwrap();
    assert_eq!(losses.value, value, "the critic's own loss");
    assert_ne!(frozen.critic.snapshot(), critic_before, "the critic learns");
    assert_eq!(frozen.critic.snapshot(), full.critic.snapshot());
    assert_eq!(frozen.critic_target.snapshot(), target_before);
    frozen.end_cycle().unwrap();
    assert_ne!(
        frozen.critic_target.snapshot(),
        target_before,
        "its target follows"
    );
    assert!(
        kept(&frozen) == before,
        "actor, its target and the state normaliser stay"
    );
    // Without the rate the frozen metric's critic does not move.
    let (mut still, _) = tiny(5);
    ContinuousAgent::freeze_metric(&mut still).unwrap();
    let critic = (still.critic.snapshot(), still.critic_target.snapshot());
    let losses = still.train_step(0, &buffer, &mut rng).unwrap();
    still.end_cycle().unwrap();
    assert_eq!(losses.value, 0.0);
    assert_eq!(
        (still.critic.snapshot(), still.critic_target.snapshot()),
        critic
    );
}

/// The tiny agent's aimer step with the anchor weight `anchor_w` and the
/// validity box `sigmas` checked against the hand computation; returns the
/// goal batch it drew.
fn aimer_step_matches_hand_computation(anchor_w: f32, sigmas: f32) -> GoalBatch {
    let (mut agent, buffer) = tiny(5);
    agent.config.aimer_anchor_weight = anchor_w;
    agent.config.validity_sigmas = sigmas;
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut gb = GoalBatch::default();
    buffer.sample_goal(5, &mut rng.clone(), &mut gb);
    let expected = expected_aimer_loss(&gb, f64::from(anchor_w), f64::from(sigmas));
    let loss = agent.aimer_step(0, &buffer, &mut rng).unwrap();
    assert!(
        (f64::from(loss) - expected).abs() < 1e-3 * expected.max(1.0),
        "{loss} vs {expected}"
    );
    gb
}

/// The validity box is `validity_sigmas` wide: a narrower one penalises
/// the targets beyond it, as the hand computation does.
#[test]
fn the_validity_penalty_holds_targets_within_its_box() {
    let gb = aimer_step_matches_hand_computation(0.0, 1.0);
    assert!(
        expected_aimer_loss(&gb, 0.0, 1.0) > expected_aimer_loss(&gb, 0.0, 3.0) + 1.0,
        "no target beyond the narrow box: the test shows nothing"
    );
}

#[test]
fn the_aimer_anchor_adds_its_distance_to_the_state_each_relabelled_goal_came_from() {
    let gb = aimer_step_matches_hand_computation(3.0, 3.0);
    assert!(
        gb.goal_from_state.contains(&1.0),
        "no relabelled goal drawn"
    );
}

#[test]
fn each_task_trains_its_own_aimer_and_weights_name_them() {
    let (mut agent, buffer) = tiny(6);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    agent.name_task("push");
    assert_eq!(agent.add_aimer("pick_and_place", &mut rng).unwrap(), 1);
    assert!(agent.add_aimer("push", &mut rng).is_err());
    assert_eq!(agent.aimer_tasks(), ["push", "pick_and_place"]);
    let (first, second) = (
        agent.aimers[0].net.snapshot(),
        agent.aimers[1].net.snapshot(),
    );
    agent.train_task_step(1, &buffer, &mut rng).unwrap();
    assert_eq!(
        first,
        agent.aimers[0].net.snapshot(),
        "task 1's step moved aimer 0"
    );
    assert_ne!(second, agent.aimers[1].net.snapshot());
    agent.train_task_step(0, &buffer, &mut rng).unwrap();
    assert_ne!(first, agent.aimers[0].net.snapshot());
    assert!(agent.train_task_step(2, &buffer, &mut rng).is_err());
    // The weights name both aimers; a node of either task loads its own.
    let map: TensorMap = agent.weights().unwrap().into_iter().collect();
    assert!(
        map.contains_key("aimer@push.0.weight")
            && map.contains_key("aimer@pick_and_place.0.weight")
    );
    let pnp = aimer_for(&map, "pick_and_place").unwrap();
    let mut served = tiny(6).0;
    served.load_weights(&pnp).unwrap();
    assert_eq!(
        served.aimers[0].net.snapshot(),
        agent.aimers[1].net.snapshot()
    );
    served
        .load_weights(&aimer_for(&map, "push").unwrap())
        .unwrap();
    assert_eq!(
        served.aimers[0].net.snapshot(),
        agent.aimers[0].net.snapshot()
    );
    let err = aimer_for(&map, "slide").unwrap_err();
    assert!(
        matches!(&err, LoadError::NoAimer { task, held }
            if task == "slide" && (held == "push, pick_and_place" || held == "pick_and_place, push")),
        "{err}"
    );
    // A one-task file is taken as it is.
    let single: TensorMap = served.weights().unwrap().into_iter().collect();
    assert_eq!(aimer_for(&single, "slide").unwrap().len(), single.len());
    // Resume: networks and optimisers of every aimer round-trip.
    let mut again = tiny(6).0;
    again.name_task("push");
    again.add_aimer("pick_and_place", &mut rng).unwrap();
    again.load_weights(&map).unwrap();
    let opt: TensorMap = agent.optimizer_state().unwrap().into_iter().collect();
    again.load_optimizer_state(&opt).unwrap();
    assert_eq!(
        again.aimers[1].net.snapshot(),
        agent.aimers[1].net.snapshot()
    );
}

#[test]
fn softplus_is_stable_and_non_negative() {
    let x = Tensor::new(&[-200.0f32, -1.0, 0.0, 1.0, 200.0], &Device::Cpu).unwrap();
    let y: Vec<f32> = softplus(&x).unwrap().to_vec1().unwrap();
    assert!(y.iter().all(|v| v.is_finite() && *v >= 0.0), "{y:?}");
    assert!((y[2] - 2f32.ln()).abs() < 1e-6 && (y[4] - 200.0).abs() < 1e-3);
}
