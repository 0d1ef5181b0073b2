//! The continuous PQM's optimisation steps: the metric (critic and
//! actor) and each aimer, with the aimer's validity penalty.

use super::*;

/// What a critic step leaves for the actor's step after it: its loss, the
/// metric batch's normalised states and targets, and the goal batch's
/// states with the aimer's targets when drawn.
pub(super) struct CriticStep {
    pub(super) loss: f32,
    states: Tensor,
    targets: Tensor,
    aimed: Option<(Tensor, Tensor)>,
}

impl ContinuousPqm {
    /// One step of the critic, then of the actor through it, on task `k`'s
    /// replay. Returns both losses.
    pub(super) fn metric_step(
        &mut self,
        k: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
    ) -> Result<(f32, f32)> {
        let for_actor = self.config.actor_aimer_weight > 0.0;
        let step = self.critic_step(k, buffer, rng, for_actor)?;
        let actor = self.actor_step(&step)?;
        Ok((step.loss, actor))
    }

    /// One step of the critic on task `k`'s replay (equation 3, plus the
    /// Bellman term on aimer `k`'s targets): what the actor's step after it
    /// reads again. A goal batch and the aimer's targets for it are drawn
    /// when the critic's term needs them or `for_actor` and the actor's does.
    pub(super) fn critic_step(
        &mut self,
        k: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
        for_actor: bool,
    ) -> Result<CriticStep> {
        let b = self.config.batch_size;
        buffer.sample_metric(b, self.config.other_targets, rng, &mut self.metric_batch);
        let mb = &self.metric_batch;
        let s = self.norm_states(&mb.states)?;
        let n = self.norm_states(&mb.next_states)?;
        let t = self.norm_states(&mb.targets)?;
        let a = matrix(&mb.actions, self.action_dim, &self.device)?;
        let a_next = Self::pre(&self.actor_target, &n, &t, true)?.tanh()?;
        let rest: Vec<f32> = Self::f(&self.critic_target, &n, &t, &a_next, true)?
            .flatten_all()?
            .to_vec1()?;
        let cap = self.config.max_steps.unwrap_or(f32::INFINITY);
        let y2: Vec<f32> = (0..b)
            .map(|i| (1.0 + (1.0 - mb.target_is_next[i]) * rest[i]).min(cap))
            .collect();
        let mut y = vec![1.0f32; b];
        y.extend(y2);
        let y = Tensor::from_vec(y, (2 * b, 1), &self.device)?;
        let ss = Tensor::cat(&[&s, &s], 0)?;
        let tt = Tensor::cat(&[&n, &t], 0)?;
        let aa = Tensor::cat(&[&a, &a], 0)?;
        let f = Self::f(&self.critic, &ss, &tt, &aa, false)?;
        let mut critic_loss = ((f - y)?.sqr()?.mean_all()? * 2.0)?;
        let w = self.config.aimer_target_weight;
        // One goal batch and the aimer's targets for it serve both terms on
        // those targets (the critic's and the actor's); the aimer is frozen.
        let aimed = if w > 0.0 || for_actor {
            buffer.sample_goal(b, rng, &mut self.goal_batch);
            Some(self.goal_batch_targets(k)?)
        } else {
            None
        };
        if let Some((sg, h)) = aimed.as_ref().filter(|_| w > 0.0) {
            critic_loss = (critic_loss + (self.aimer_target_loss(sg, h)? * f64::from(w))?)?;
        }
        self.critic_opt.backward_step(&critic_loss)?;
        Ok(CriticStep {
            loss: critic_loss.to_scalar()?,
            states: s,
            targets: t,
            aimed,
        })
    }

    /// One step of the actor through the critic as `step` left it, on that
    /// step's states and targets (and the aimer's targets, weighted by
    /// [`ContinuousPqmConfig::actor_aimer_weight`]). Returns its loss.
    fn actor_step(&mut self, step: &CriticStep) -> Result<f32> {
        let (s, t) = (&step.states, &step.targets);
        let pre = Self::pre(&self.actor, s, t, false)?;
        let f_pi = Self::f(&self.critic, s, t, &pre.tanh()?, true)?;
        let l2 = f64::from(self.config.action_l2);
        let mut actor_loss = (f_pi.mean_all()? + (pre.sqr()?.mean_all()? * l2)?)?;
        let wa = self.config.actor_aimer_weight;
        if let Some((sg, h)) = step.aimed.as_ref().filter(|_| wa > 0.0) {
            let pre_h = Self::pre(&self.actor, sg, h, false)?;
            let f_h = Self::f(&self.critic, sg, h, &pre_h.tanh()?, true)?;
            let on_aimer = (f_h.mean_all()? + (pre_h.sqr()?.mean_all()? * l2)?)?;
            actor_loss = (actor_loss + (on_aimer * f64::from(wa))?)?;
        }
        self.actor_opt.backward_step(&actor_loss)?;
        Ok(actor_loss.to_scalar()?)
    }

    /// The goal batch's states and aimer `k`'s targets for them, both
    /// normalised (aimer frozen).
    pub(super) fn goal_batch_targets(&self, k: usize) -> Result<(Tensor, Tensor)> {
        let gb = &self.goal_batch;
        let s = self.norm_states(&gb.states)?;
        let (indices, norm) = self.goal_of(k);
        let g = matrix(&norm.normalize(&gb.goals), indices.len(), &self.device)?;
        let h = self.aimers[k]
            .net
            .forward_frozen(&Tensor::cat(&[&s, &g], 1)?)?;
        Ok((s, h))
    }

    /// The Bellman residual of the critic on the aimer's targets `h` for the
    /// goal batch's states `s` (see
    /// [`ContinuousPqmConfig::aimer_target_weight`]).
    pub(super) fn aimer_target_loss(&self, s: &Tensor, h: &Tensor) -> Result<Tensor> {
        let gb = &self.goal_batch;
        let n = self.norm_states(&gb.next_states)?;
        let a = matrix(&gb.actions, self.action_dim, &self.device)?;
        let a_next = Self::pre(&self.actor_target, &n, h, true)?.tanh()?;
        let mut y = (Self::f(&self.critic_target, &n, h, &a_next, true)? + 1.0)?;
        if let Some(cap) = self.config.max_steps {
            y = y.minimum(f64::from(cap))?;
        }
        let f = Self::f(&self.critic, s, h, &a, false)?;
        Ok((f - y)?.sqr()?.mean_all()?)
    }

    pub(super) fn aimer_step(
        &mut self,
        k: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
    ) -> Result<f32> {
        let b = self.config.batch_size;
        let indices = self.goal_of(k).0.to_vec();
        let dg = indices.len();
        buffer.sample_goal(b, rng, &mut self.goal_batch);
        let s = self.norm_states(&self.goal_batch.states)?;
        let goals = self.goal_batch.goals.clone();
        let h = self.aim_norm_with(k, &s, &goals)?;
        let a = Self::pre(&self.actor, &s, &h, true)?.tanh()?;
        let f = Self::f(&self.critic, &s, &h, &a, true)?;
        let (mean, std) = self.stats()?;
        let raw = h.broadcast_mul(&std)?.broadcast_add(&mean)?;
        let idx = Tensor::from_vec(
            indices.iter().map(|&i| i as u32).collect::<Vec<_>>(),
            dg,
            &self.device,
        )?;
        let g = matrix(&goals, dg, &self.device)?;
        let dist = ((raw.index_select(&idx, 1)? - g)?.sqr()?.sum(1)? + 1e-8)?.sqrt()?;
        let v = self.validity(&h, &raw)?;
        let c = &self.config;
        let mut loss = ((f.mean_all()? + (dist.mean_all()? * f64::from(c.lambda1))?)?
            + (v.mean_all()? * f64::from(c.lambda2))?)?;
        if c.aimer_anchor_weight > 0.0 {
            let w = f64::from(c.aimer_anchor_weight);
            let anchor = self.norm_states(&self.goal_batch.goal_states)?;
            let mask = Tensor::from_slice(&self.goal_batch.goal_from_state, (b, 1), &self.device)?;
            let sq = (h - anchor)?.sqr()?.sum_keepdim(1)?;
            loss = (loss + ((sq * mask)?.mean_all()? * w)?)?;
        }
        self.aimers[k].opt.backward_step(&loss)?;
        Ok(loss.to_scalar()?)
    }

    /// The validity penalty per sample (see the module doc).
    pub(super) fn validity(&self, h_norm: &Tensor, raw: &Tensor) -> candle_core::Result<Tensor> {
        let box_sigmas = f64::from(self.config.validity_sigmas);
        let mut v = (h_norm.abs()? - box_sigmas)?.relu()?.sqr()?.sum(1)?;
        for d in &self.differences {
            let minuend = raw.narrow(1, d.minuend, d.len)?;
            let subtrahend = raw.narrow(1, d.subtrahend, d.len)?;
            let diff = raw.narrow(1, d.at, d.len)?;
            let incons = ((diff - (minuend - subtrahend)?)? * d.per_unit)?
                .sqr()?
                .sum(1)?;
            v = (v + incons)?;
        }
        Ok(v)
    }
}
