//! The continuous PQM's optimisation steps: the metric (critic and
//! actor) and each aimer, with the aimer's validity penalty.

use super::*;

/// What a critic step reads, drawn and normalised before it: the metric
/// batch (states, next states, targets, actions, and which targets are the
/// next state) and, when drawn, the goal batch's states with the aimer's
/// targets for them and its next states and actions. The actor's step reads
/// the same states, targets and aimed pairs.
pub(super) struct CriticBatch {
    states: Tensor,
    next: Tensor,
    targets: Tensor,
    actions: Tensor,
    target_is_next: Vec<f32>,
    aimed: Option<(Tensor, Tensor)>,
    aimed_next: Option<(Tensor, Tensor)>,
}

/// What a critic step leaves for the actor's step after it: its loss and
/// the batch it learnt from.
pub(super) struct CriticStep {
    pub(super) loss: f32,
    batch: CriticBatch,
}

/// The networks a critic update writes (the critic and its optimiser) and
/// reads (both target networks), apart from the rest of the learner so the
/// update can run on a thread of its own ([`ContinuousPqmConfig::parallel_updates`]).
pub(super) struct CriticNets<'a> {
    pub(super) critic: &'a mut Mlp,
    pub(super) opt: &'a mut Adam,
    pub(super) critic_target: &'a Mlp,
    pub(super) actor_target: &'a Mlp,
    pub(super) config: &'a ContinuousPqmConfig,
}

impl CriticNets<'_> {
    /// One Adam step of the critic on `batch` (equation 3, plus the Bellman
    /// term on the aimer's targets weighted by
    /// [`ContinuousPqmConfig::aimer_target_weight`]). Returns its loss.
    pub(super) fn update(self, batch: &CriticBatch) -> Result<f32> {
        let config = self.config;
        let b = batch.target_is_next.len();
        let device = batch.states.device();
        let a_next =
            ContinuousPqm::pre(self.actor_target, &batch.next, &batch.targets, true)?.tanh()?;
        let rest: Vec<f32> = ContinuousPqm::f(
            self.critic_target,
            &batch.next,
            &batch.targets,
            &a_next,
            true,
        )?
        .flatten_all()?
        .to_vec1()?;
        let cap = config.max_steps.unwrap_or(f32::INFINITY);
        let y2: Vec<f32> = (0..b)
            .map(|i| (1.0 + (1.0 - batch.target_is_next[i]) * rest[i]).min(cap))
            .collect();
        let mut y = vec![1.0f32; b];
        y.extend(y2);
        let y = Tensor::from_vec(y, (2 * b, 1), device)?;
        let ss = Tensor::cat(&[&batch.states, &batch.states], 0)?;
        let tt = Tensor::cat(&[&batch.next, &batch.targets], 0)?;
        let aa = Tensor::cat(&[&batch.actions, &batch.actions], 0)?;
        let f = ContinuousPqm::f(self.critic, &ss, &tt, &aa, false)?;
        let mut critic_loss = ((f - y)?.sqr()?.mean_all()? * 2.0)?;
        let aimed = batch.aimed.as_ref().zip(batch.aimed_next.as_ref());
        if let Some(((sg, h), (n, a))) = aimed {
            let term = self.aimer_target_loss(sg, h, n, a)?;
            critic_loss = (critic_loss + (term * f64::from(config.aimer_target_weight))?)?;
        }
        self.opt.backward_step(&critic_loss)?;
        Ok(critic_loss.to_scalar()?)
    }

    /// The Bellman residual of the critic on the aimer's targets `h` for the
    /// goal batch's states `s`, next states `n` and actions `a` (see
    /// [`ContinuousPqmConfig::aimer_target_weight`]).
    fn aimer_target_loss(&self, s: &Tensor, h: &Tensor, n: &Tensor, a: &Tensor) -> Result<Tensor> {
        let a_next = ContinuousPqm::pre(self.actor_target, n, h, true)?.tanh()?;
        let mut y = (ContinuousPqm::f(self.critic_target, n, h, &a_next, true)? + 1.0)?;
        if let Some(cap) = self.config.max_steps {
            y = y.minimum(f64::from(cap))?;
        }
        let f = ContinuousPqm::f(self.critic, s, h, a, false)?;
        Ok((f - y)?.sqr()?.mean_all()?)
    }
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
        let actor = self.actor_step(&step.batch)?;
        Ok((step.loss, actor))
    }

    /// One step of the critic on task `k`'s replay (equation 3, plus the
    /// Bellman term on aimer `k`'s targets): what the actor's step after it
    /// reads again.
    pub(super) fn critic_step(
        &mut self,
        k: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
        for_actor: bool,
    ) -> Result<CriticStep> {
        let batch = self.draw_critic_batch(k, buffer, rng, for_actor)?;
        let loss = self.critic_nets().update(&batch)?;
        Ok(CriticStep { loss, batch })
    }

    /// [`Self::train_task_step`] with the critic's update on a second thread
    /// ([`ContinuousPqmConfig::parallel_updates`]): the batches are drawn
    /// first, in the sequential order (so the same random draws); then the
    /// critic learns on its thread while the actor and then aimer `k` learn
    /// here through a copy of the critic as the step found it.
    pub(super) fn train_task_step_parallel(
        &mut self,
        k: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
    ) -> Result<StepLosses> {
        let for_actor = self.config.actor_aimer_weight > 0.0;
        let batch = self.draw_critic_batch(k, buffer, rng, for_actor)?;
        // The critic and its optimiser go to the critic's thread; the copy
        // stands in for it here, and the targets, which nothing writes
        // during a step, are read there through second handles.
        let found = self.critic.deep_copy()?;
        let mut critic = std::mem::replace(&mut self.critic, found);
        let mut opt = std::mem::replace(
            &mut self.critic_opt,
            Adam::new(Vec::new(), self.config.adam)?,
        );
        let (critic_target, actor_target) = (self.critic_target.share(), self.actor_target.share());
        let config = self.config.clone();
        let (value, actor, aimer) = std::thread::scope(|scope| {
            let critic_thread = scope.spawn(|| {
                let nets = CriticNets {
                    critic: &mut critic,
                    opt: &mut opt,
                    critic_target: &critic_target,
                    actor_target: &actor_target,
                    config: &config,
                };
                nets.update(&batch)
            });
            let actor = self.actor_step(&batch);
            let aimer = actor.is_ok().then(|| self.aimer_step(k, buffer, rng));
            let value = critic_thread
                .join()
                .expect("the critic's update does not panic");
            (value, actor, aimer)
        });
        self.critic = critic;
        self.critic_opt = opt;
        Ok(StepLosses {
            value: value?,
            actor: actor?,
            aimer: aimer.expect("the actor's step succeeded")?,
        })
    }

    /// The critic with its optimiser and target networks, to update.
    pub(super) fn critic_nets(&mut self) -> CriticNets<'_> {
        CriticNets {
            critic: &mut self.critic,
            opt: &mut self.critic_opt,
            critic_target: &self.critic_target,
            actor_target: &self.actor_target,
            config: &self.config,
        }
    }

    /// A critic step's batch from task `k`'s replay: the metric batch, then
    /// a goal batch with aimer `k`'s targets for it when the critic's term
    /// on them is weighted or `for_actor` and the actor's is (one goal batch
    /// serves both; the aimer is frozen).
    pub(super) fn draw_critic_batch(
        &mut self,
        k: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
        for_actor: bool,
    ) -> Result<CriticBatch> {
        let b = self.config.batch_size;
        buffer.sample_metric(b, self.config.other_targets, rng, &mut self.metric_batch);
        let mb = &self.metric_batch;
        let weighted = self.config.aimer_target_weight > 0.0;
        let mut batch = CriticBatch {
            states: self.norm_states(&mb.states)?,
            next: self.norm_states(&mb.next_states)?,
            targets: self.norm_states(&mb.targets)?,
            actions: matrix(&mb.actions, self.action_dim, &self.device)?,
            target_is_next: mb.target_is_next.clone(),
            aimed: None,
            aimed_next: None,
        };
        if weighted || for_actor {
            buffer.sample_goal(b, rng, &mut self.goal_batch);
            batch.aimed = Some(self.goal_batch_targets(k)?);
            if weighted {
                let gb = &self.goal_batch;
                let n = self.norm_states(&gb.next_states)?;
                batch.aimed_next = Some((n, matrix(&gb.actions, self.action_dim, &self.device)?));
            }
        }
        Ok(batch)
    }

    /// One step of the actor through the critic as it stands, on a critic
    /// batch's states and targets (and the aimer's targets, weighted by
    /// [`ContinuousPqmConfig::actor_aimer_weight`]). Returns its loss.
    pub(super) fn actor_step(&mut self, step: &CriticBatch) -> Result<f32> {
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
