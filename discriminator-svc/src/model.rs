//! Per-agent discriminator pair (behavior `D_φ(s, a)` and transition `D_φ̄(s, a, s')`), their
//! input encoding, batched scoring and the BCE training step (DESIGN §3).
//!
//! Inputs are `[s, one_hot(a)]` (behavior) and `[s, one_hot(a), s']` (transition), packed
//! row-major. Both networks output one logit; demonstrations are labelled 1, policy rows 0.

use pegmarl_core::config::{DiscriminatorConfig, TransitionInput};
use pegmarl_core::demo::AgentDemos;
use pegmarl_nn::{Adam, AdamConfig, Mlp, MlpSpec, MlpWorkspace, bce_with_logits, sigmoid};
use rand::Rng;

/// Step of the central finite difference that turns the gradient penalty's second derivative
/// into two first-order backward passes (see [`Trainer`]). With f32 networks whose outputs are
/// O(1), 1e-2 balances truncation error (O(h²)) against rounding error (O(ε/h)).
const GP_DIFFERENCE_STEP: f32 = 1e-2;

/// Shape of one agent's personal view and how it is encoded for the networks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentLayout {
    /// Personal state dimension `P`.
    pub personal_dim: usize,
    /// Number of discrete actions `A`.
    pub num_actions: usize,
    /// How states enter the networks.
    pub encoding: InputEncoding,
}

/// How personal states enter the discriminators (`discriminator.transition_input` and
/// `discriminator.state_scale`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputEncoding {
    /// How `s'` enters the transition input.
    pub transition: TransitionInput,
    /// Factor on every state value (`s` and `s'`) before the networks.
    pub state_scale: f32,
}

impl InputEncoding {
    /// `[s, one_hot(a), s']` with states as the environment gives them (the defaults).
    pub const PLAIN: InputEncoding = InputEncoding {
        transition: TransitionInput::NextState,
        state_scale: 1.0,
    };

    /// The encoding a config asks for.
    pub fn of(cfg: &DiscriminatorConfig) -> Self {
        InputEncoding {
            transition: cfg.transition_input,
            state_scale: cfg.state_scale as f32,
        }
    }
}

impl Default for InputEncoding {
    fn default() -> Self {
        InputEncoding::PLAIN
    }
}

impl AgentLayout {
    /// Width of the behavior input `P + A`.
    pub fn behavior_input(&self) -> usize {
        self.personal_dim + self.num_actions
    }

    /// Width of the transition input `2P + A`.
    pub fn transition_input(&self) -> usize {
        2 * self.personal_dim + self.num_actions
    }
}

/// Packed `(s, a, s')` rows of one agent, borrowed.
#[derive(Debug, Clone, Copy)]
pub struct Rows<'a> {
    /// `rows × P` states.
    pub states: &'a [f32],
    /// One action per row.
    pub actions: &'a [u32],
    /// `rows × P` next states (may be empty where only the behavior input is needed).
    pub next_states: &'a [f32],
}

impl<'a> Rows<'a> {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Whether there is no row.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// The rows of a demonstration set.
    pub fn of_demos(demos: &'a AgentDemos) -> Self {
        Rows {
            states: &demos.states,
            actions: &demos.actions,
            next_states: &demos.next_states,
        }
    }
}

/// Appends row `r` of `rows` as a behavior (`with_next = false`) or transition input.
fn push_input(
    layout: &AgentLayout,
    rows: &Rows<'_>,
    r: usize,
    with_next: bool,
    out: &mut Vec<f32>,
) {
    let p = layout.personal_dim;
    let scale = layout.encoding.state_scale;
    let state = &rows.states[r * p..(r + 1) * p];
    out.extend(state.iter().map(|v| v * scale));
    let one_hot_start = out.len();
    out.resize(one_hot_start + layout.num_actions, 0.0);
    out[one_hot_start + rows.actions[r] as usize] = 1.0;
    if with_next {
        let next = &rows.next_states[r * p..(r + 1) * p];
        match layout.encoding.transition {
            TransitionInput::NextState => out.extend(next.iter().map(|n| n * scale)),
            TransitionInput::Delta => {
                out.extend(next.iter().zip(state).map(|(n, s)| (n - s) * scale));
            }
        }
    }
}

/// Encodes every row of `rows` into `out` (cleared first).
pub fn encode(layout: &AgentLayout, rows: &Rows<'_>, with_next: bool, out: &mut Vec<f32>) {
    out.clear();
    for r in 0..rows.len() {
        push_input(layout, rows, r, with_next, out);
    }
}

/// The two discriminators of one agent.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscriminatorPair {
    /// `D_φ(s, a)`.
    pub behavior: Mlp,
    /// `D_φ̄(s, a, s')`.
    pub transition: Mlp,
}

impl DiscriminatorPair {
    /// Network shapes for an agent's layout and the config.
    pub fn specs(layout: &AgentLayout, cfg: &DiscriminatorConfig) -> (MlpSpec, MlpSpec) {
        let spec = |input| MlpSpec {
            input,
            hidden: cfg.hidden.clone(),
            output: 1,
            activation: cfg.activation,
        };
        (
            spec(layout.behavior_input()),
            spec(layout.transition_input()),
        )
    }

    /// Freshly initialised networks (orthogonal init with the config's gains).
    pub fn new(layout: &AgentLayout, cfg: &DiscriminatorConfig, rng: &mut impl Rng) -> Self {
        let (b, t) = Self::specs(layout, cfg);
        let (hg, og) = (cfg.init_hidden_gain as f32, cfg.init_output_gain as f32);
        DiscriminatorPair {
            behavior: Mlp::new(b, hg, og, rng),
            transition: Mlp::new(t, hg, og, rng),
        }
    }
}

/// Reusable buffers for scoring batches; one per concurrent request.
#[derive(Debug, Default)]
pub struct Scorer {
    input: Vec<f32>,
    ws: MlpWorkspace,
    /// Behavior logits of the last [`Scorer::score`].
    pub behavior_logits: Vec<f32>,
    /// Transition logits of the last [`Scorer::score`] (empty without next states).
    pub transition_logits: Vec<f32>,
}

impl Scorer {
    /// Computes the behavior logits of `rows` and, when `rows.next_states` is non-empty, the
    /// transition logits. Allocates nothing once the buffers have grown to the batch.
    pub fn score(&mut self, pair: &DiscriminatorPair, layout: &AgentLayout, rows: &Rows<'_>) {
        let n = rows.len();
        encode(layout, rows, false, &mut self.input);
        self.behavior_logits.clear();
        self.behavior_logits
            .extend_from_slice(pair.behavior.forward(&self.input, n, &mut self.ws));
        self.transition_logits.clear();
        if !rows.next_states.is_empty() {
            encode(layout, rows, true, &mut self.input);
            self.transition_logits
                .extend_from_slice(pair.transition.forward(&self.input, n, &mut self.ws));
        }
    }
}

/// Loss and accuracy of one network after an update.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NetStats {
    /// Mean BCE over the gradient steps of the update (without the penalty).
    pub loss: f32,
    /// Mean gradient penalty over the steps (0 when disabled).
    pub gradient_penalty: f32,
    /// Fraction of policy rows with `D < 0.5`, after the update.
    pub accuracy_policy: f32,
    /// Fraction of sampled demonstration rows (up to [`ACCURACY_DEMO_ROWS`]) with `D ≥ 0.5`,
    /// after the update.
    pub accuracy_expert: f32,
    /// Mean `D` over the policy rows, after the update.
    pub d_policy_mean: f32,
}

/// Statistics of one agent's update.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateStats {
    /// Behavior discriminator.
    pub behavior: NetStats,
    /// Transition discriminator.
    pub transition: NetStats,
    /// Gradient steps taken per network.
    pub gradient_steps: u32,
}

/// The rows of one gradient step: policy rows (label 0) and demonstration rows (label 1).
#[derive(Debug, Clone, Copy)]
struct Minibatch<'a> {
    policy: &'a Rows<'a>,
    policy_idx: &'a [usize],
    demos: &'a Rows<'a>,
    demo_idx: &'a [usize],
}

/// Largest forward pass after an update, in rows: the network's buffers stay the size of a
/// training minibatch (1,024 rows at the default `batch_size`) instead of growing to every
/// policy row of the request (which took the lava-4 service from ~25 to ~55 MiB resident).
pub const FORWARD_CHUNK_ROWS: usize = 1024;

/// Training state of one network: parameters, optimiser and scratch buffers.
#[derive(Debug)]
pub struct NetTrainer {
    /// The network being trained.
    pub net: Mlp,
    /// Its optimiser.
    pub adam: Adam,
    with_next: bool,
    input: Vec<f32>,
    labels: Vec<f32>,
    grad_out: Vec<f32>,
    grads: Vec<f32>,
    interpolates: Vec<f32>,
    penalty: PenaltyScratch,
    ws: MlpWorkspace,
}

impl NetTrainer {
    /// Wraps a network and its optimiser; `with_next` selects the transition input.
    pub fn new(net: Mlp, adam: Adam, with_next: bool) -> Self {
        let n = net.num_params();
        NetTrainer {
            net,
            adam,
            with_next,
            input: Vec::new(),
            labels: Vec::new(),
            grad_out: Vec::new(),
            grads: vec![0.0; n],
            interpolates: Vec::new(),
            penalty: PenaltyScratch::default(),
            ws: MlpWorkspace::new(),
        }
    }

    /// One Adam step on policy rows `policy_idx` (label 0) against demonstration rows
    /// `demo_idx` (label 1), plus the gradient penalty if `gp_weight > 0`. Returns (BCE, penalty).
    fn step(
        &mut self,
        layout: &AgentLayout,
        mb: &Minibatch<'_>,
        gp_weight: f32,
        rng: &mut impl Rng,
    ) -> (f32, f32) {
        let Minibatch {
            policy,
            policy_idx,
            demos,
            demo_idx,
        } = *mb;
        self.input.clear();
        for &r in policy_idx {
            push_input(layout, policy, r, self.with_next, &mut self.input);
        }
        for &r in demo_idx {
            push_input(layout, demos, r, self.with_next, &mut self.input);
        }
        let n = policy_idx.len() + demo_idx.len();
        self.labels.clear();
        self.labels.resize(policy_idx.len(), 0.0);
        self.labels.resize(n, 1.0);
        self.grad_out.resize(n, 0.0);
        self.grads.iter_mut().for_each(|g| *g = 0.0);
        let logits = self.net.forward(&self.input, n, &mut self.ws);
        let loss = bce_with_logits(logits, &self.labels, &mut self.grad_out);
        self.net
            .backward(&mut self.ws, &self.grad_out, &mut self.grads, None);
        let penalty = if gp_weight > 0.0 {
            let pairs = policy_idx.len().min(demo_idx.len());
            let width = if self.with_next {
                layout.transition_input()
            } else {
                layout.behavior_input()
            };
            self.add_gradient_penalty(width, pairs, gp_weight, rng)
        } else {
            0.0
        };
        self.adam.step(self.net.params_mut(), &self.grads);
        (loss, penalty)
    }

    /// Adds the gradient of the penalty on interpolates `x̂_k = ε_k·x_expert,k + (1 − ε_k)·x_policy,k`
    /// to `self.grads`, pairing policy row k with demonstration row k of the current minibatch
    /// (rows `k` and `m + k` of `self.input`, the `m` policy rows first). Returns the penalty.
    fn add_gradient_penalty(
        &mut self,
        width: usize,
        pairs: usize,
        weight: f32,
        rng: &mut impl Rng,
    ) -> f32 {
        let m_policy = self.labels.iter().filter(|&&y| y == 0.0).count();
        self.interpolates.clear();
        for k in 0..pairs {
            let eps: f32 = rng.random();
            let p = &self.input[k * width..(k + 1) * width];
            let e = &self.input[(m_policy + k) * width..(m_policy + k + 1) * width];
            self.interpolates
                .extend(p.iter().zip(e).map(|(p, e)| eps * e + (1.0 - eps) * p));
        }
        add_penalty_gradient(
            &self.net,
            &self.interpolates,
            width,
            weight,
            &mut self.penalty,
            &mut self.grads,
        )
    }

    /// The logits of rows `idx` of `rows`, into `out`, in forward passes of at most
    /// [`FORWARD_CHUNK_ROWS`] rows (each row's logit does not depend on the pass it is in).
    fn logits(&mut self, layout: &AgentLayout, rows: &Rows<'_>, idx: &[usize], out: &mut Vec<f32>) {
        out.clear();
        for chunk in idx.chunks(FORWARD_CHUNK_ROWS) {
            self.input.clear();
            for &r in chunk {
                push_input(layout, rows, r, self.with_next, &mut self.input);
            }
            out.extend_from_slice(self.net.forward(&self.input, chunk.len(), &mut self.ws));
        }
    }

    /// `D` of rows `idx` of `rows`, into `out`.
    fn probabilities(
        &mut self,
        layout: &AgentLayout,
        rows: &Rows<'_>,
        idx: &[usize],
        out: &mut Vec<f32>,
    ) {
        self.logits(layout, rows, idx, out);
        out.iter_mut().for_each(|l| *l = sigmoid(*l));
    }
}

/// Reusable buffers of [`add_penalty_gradient`].
#[derive(Debug, Default)]
struct PenaltyScratch {
    grad_out: Vec<f32>,
    grad_input: Vec<f32>,
    discarded_grads: Vec<f32>,
    shifted: Vec<f32>,
    ws: MlpWorkspace,
}

/// Adds to `grads` the parameter gradient of the gradient penalty
/// `P = λ · mean_k (‖∇ₓf(x̂_k)‖ − 1)²` over the rows `x̂_k` of `interpolates` (`width` values
/// each) and returns `P`.
///
/// Why no double backprop: with `g = ∇ₓf(x̂)` and `u = g/‖g‖`, the parameter gradient is
/// `2λ/m (‖g‖ − 1) · (∂g/∂θ)ᵀu`, and `(∂g/∂θ)ᵀu = ∇_θ (∂f/∂u)(x̂) ≈
/// [∇_θ f(x̂ + hu) − ∇_θ f(x̂ − hu)] / 2h` (u held fixed): two ordinary backward passes. The test
/// `gradient_penalty_gradient_matches_finite_differences` checks this against the penalty itself.
fn add_penalty_gradient(
    net: &Mlp,
    interpolates: &[f32],
    width: usize,
    weight: f32,
    s: &mut PenaltyScratch,
    grads: &mut [f32],
) -> f32 {
    let pairs = interpolates.len() / width;
    if pairs == 0 {
        return 0.0;
    }
    // g_k = ∇ₓ f(x̂_k): the backward pass of the sum of the outputs.
    s.grad_out.clear();
    s.grad_out.resize(pairs, 1.0);
    s.grad_input.resize(pairs * width, 0.0);
    s.discarded_grads.clear();
    s.discarded_grads.resize(net.num_params(), 0.0);
    let _ = net.forward(interpolates, pairs, &mut s.ws);
    net.backward(
        &mut s.ws,
        &s.grad_out,
        &mut s.discarded_grads,
        Some(&mut s.grad_input),
    );
    // Rows x̂ + h·u, then x̂ − h·u, each with its backward weight ±c_k / 2h.
    let h = GP_DIFFERENCE_STEP;
    let mut penalty = 0.0f64;
    s.grad_out.clear();
    s.shifted.clear();
    for sign in [1.0f32, -1.0] {
        for k in 0..pairs {
            let g = &s.grad_input[k * width..(k + 1) * width];
            let x = &interpolates[k * width..(k + 1) * width];
            let norm = g.iter().map(|v| v * v).sum::<f32>().sqrt();
            if sign > 0.0 {
                penalty += f64::from((norm - 1.0).powi(2));
            }
            // At g = 0 the norm is not differentiable; its direction contributes nothing.
            let (c, inv) = if norm > 0.0 {
                (2.0 * weight * (norm - 1.0) / pairs as f32, 1.0 / norm)
            } else {
                (0.0, 0.0)
            };
            s.shifted
                .extend(x.iter().zip(g).map(|(x, g)| x + sign * h * g * inv));
            s.grad_out.push(sign * c / (2.0 * h));
        }
    }
    let _ = net.forward(&s.shifted, 2 * pairs, &mut s.ws);
    net.backward(&mut s.ws, &s.grad_out, grads, None);
    weight * (penalty / pairs as f64) as f32
}

/// Demonstration rows sampled (with replacement) for the expert accuracy reported after an
/// update: a diagnostic, estimated to about ±1.6 % (one standard deviation at 50 %) from this
/// many rows. Scoring as many rows as the update's policy rows (4,096 on lava-4) was about an
/// eighth of the service's network work, and changed no reward.
pub const ACCURACY_DEMO_ROWS: usize = 1024;

/// Training state of one agent's two discriminators.
#[derive(Debug)]
pub struct AgentTrainer {
    /// The agent's layout.
    pub layout: AgentLayout,
    /// Behavior discriminator.
    pub behavior: NetTrainer,
    /// Transition discriminator.
    pub transition: NetTrainer,
    policy_idx: Vec<usize>,
    demo_idx: Vec<usize>,
    probs: Vec<f32>,
    /// Logits of every policy row of the last [`AgentTrainer::update`], after it.
    policy_logits: PolicyLogits,
}

/// The updated networks' logits of every policy row of an update, in row order: exactly what
/// [`Scorer::score`] computes for those rows with the new weights.
#[derive(Debug, Default)]
pub struct PolicyLogits {
    /// `D_φ` logits.
    pub behavior: Vec<f32>,
    /// `D_φ̄` logits.
    pub transition: Vec<f32>,
}

impl AgentTrainer {
    /// A trainer for `pair` with fresh optimisers.
    pub fn new(layout: AgentLayout, pair: DiscriminatorPair, cfg: &DiscriminatorConfig) -> Self {
        let adam = |n| Adam::new(n, AdamConfig::from_settings(cfg.lr, &cfg.adam));
        let (b, t) = (pair.behavior.num_params(), pair.transition.num_params());
        Self::from_parts(
            layout,
            NetTrainer::new(pair.behavior, adam(b), false),
            NetTrainer::new(pair.transition, adam(t), true),
        )
    }

    /// A trainer from restored networks and optimisers.
    pub fn from_parts(layout: AgentLayout, behavior: NetTrainer, transition: NetTrainer) -> Self {
        AgentTrainer {
            layout,
            behavior,
            transition,
            policy_idx: Vec::new(),
            demo_idx: Vec::new(),
            probs: Vec::new(),
            policy_logits: PolicyLogits::default(),
        }
    }

    /// The logits of every policy row of the last update, with the weights after it.
    pub fn policy_logits(&self) -> &PolicyLogits {
        &self.policy_logits
    }

    /// The current networks (a copy, for publishing an immutable snapshot).
    pub fn pair(&self) -> DiscriminatorPair {
        DiscriminatorPair {
            behavior: self.behavior.net.clone(),
            transition: self.transition.net.clone(),
        }
    }

    /// Trains both networks for `cfg.epochs` passes over `policy` in shuffled minibatches of
    /// `cfg.batch_size` rows, each against as many demonstration rows drawn uniformly with
    /// replacement. `demos` must be non-empty and `policy` must carry next states.
    pub fn update(
        &mut self,
        cfg: &DiscriminatorConfig,
        policy: &Rows<'_>,
        demos: &Rows<'_>,
        rng: &mut impl Rng,
    ) -> UpdateStats {
        assert!(!demos.is_empty(), "update needs demonstrations");
        let n = policy.len();
        let batch = (cfg.batch_size as usize).min(n).max(1);
        let gp = cfg.gradient_penalty as f32;
        self.policy_idx.clear();
        self.policy_idx.extend(0..n);
        let mut sums = [0.0f64; 4];
        let mut steps = 0u32;
        for _ in 0..cfg.epochs {
            shuffle(&mut self.policy_idx, rng);
            for chunk_start in (0..n).step_by(batch) {
                let chunk = &self.policy_idx[chunk_start..(chunk_start + batch).min(n)];
                self.demo_idx.clear();
                self.demo_idx
                    .extend((0..chunk.len()).map(|_| rng.random_range(0..demos.len())));
                let mb = Minibatch {
                    policy,
                    policy_idx: chunk,
                    demos,
                    demo_idx: &self.demo_idx,
                };
                let (lb, pb) = self.behavior.step(&self.layout, &mb, gp, rng);
                let (lt, pt) = self.transition.step(&self.layout, &mb, gp, rng);
                for (s, v) in sums.iter_mut().zip([lb, pb, lt, pt]) {
                    *s += f64::from(v);
                }
                steps += 1;
            }
        }
        let mean = |s: f64| (s / f64::from(steps.max(1))) as f32;
        // Accuracy after the update on all policy rows (their logits are the shaping's too) and
        // on up to ACCURACY_DEMO_ROWS sampled demonstration rows.
        self.policy_idx.clear();
        self.policy_idx.extend(0..n);
        self.demo_idx.clear();
        self.demo_idx
            .extend((0..n.min(ACCURACY_DEMO_ROWS)).map(|_| rng.random_range(0..demos.len())));
        let mut stats = UpdateStats {
            gradient_steps: steps,
            ..UpdateStats::default()
        };
        for (which, (loss, penalty)) in [(0, (sums[0], sums[1])), (1, (sums[2], sums[3]))] {
            let (net, logits) = if which == 0 {
                (&mut self.behavior, &mut self.policy_logits.behavior)
            } else {
                (&mut self.transition, &mut self.policy_logits.transition)
            };
            net.logits(&self.layout, policy, &self.policy_idx, logits);
            self.probs.clear();
            self.probs.extend(logits.iter().map(|&l| sigmoid(l)));
            let acc_policy = fraction(&self.probs, |d| d < 0.5);
            let d_mean = self.probs.iter().map(|&d| f64::from(d)).sum::<f64>() / n.max(1) as f64;
            net.probabilities(&self.layout, demos, &self.demo_idx, &mut self.probs);
            let acc_expert = fraction(&self.probs, |d| d >= 0.5);
            let s = NetStats {
                loss: mean(loss),
                gradient_penalty: mean(penalty),
                accuracy_policy: acc_policy,
                accuracy_expert: acc_expert,
                d_policy_mean: d_mean as f32,
            };
            if which == 0 {
                stats.behavior = s;
            } else {
                stats.transition = s;
            }
        }
        stats
    }
}

fn fraction(values: &[f32], pred: impl Fn(f32) -> bool) -> f32 {
    if values.is_empty() {
        return 0.0;
    }
    values.iter().filter(|&&v| pred(v)).count() as f32 / values.len() as f32
}

/// Fisher–Yates shuffle with the caller's (seeded) generator.
fn shuffle(values: &mut [usize], rng: &mut impl Rng) {
    for i in (1..values.len()).rev() {
        let j = rng.random_range(0..=i);
        values.swap(i, j);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    const LAYOUT: AgentLayout = AgentLayout {
        personal_dim: 2,
        num_actions: 3,
        encoding: InputEncoding::PLAIN,
    };

    #[test]
    fn inputs_are_state_one_hot_and_next_state() {
        let rows = Rows {
            states: &[0.1, 0.2, 0.5, 0.6],
            actions: &[2, 0],
            next_states: &[0.3, 0.4, 0.7, 0.8],
        };
        let mut out = Vec::new();
        encode(&LAYOUT, &rows, false, &mut out);
        assert_eq!(out, [0.1, 0.2, 0.0, 0.0, 1.0, 0.5, 0.6, 1.0, 0.0, 0.0]);
        encode(&LAYOUT, &rows, true, &mut out);
        assert_eq!(
            out,
            [
                0.1, 0.2, 0.0, 0.0, 1.0, 0.3, 0.4, 0.5, 0.6, 1.0, 0.0, 0.0, 0.7, 0.8
            ]
        );
        let delta = AgentLayout {
            encoding: InputEncoding {
                transition: TransitionInput::Delta,
                state_scale: 1.0,
            },
            ..LAYOUT
        };
        encode(&delta, &rows, true, &mut out);
        let expected = [
            0.1, 0.2, 0.0, 0.0, 1.0, 0.2, 0.2, 0.5, 0.6, 1.0, 0.0, 0.0, 0.2, 0.2,
        ];
        assert_eq!(out.len(), expected.len());
        for (o, e) in out.iter().zip(expected) {
            assert!((o - e).abs() < 1e-6, "{out:?}");
        }
        // `state_scale` multiplies s and s' (or s' − s), never the one-hot action.
        let scaled = AgentLayout {
            encoding: InputEncoding {
                transition: TransitionInput::Delta,
                state_scale: 10.0,
            },
            ..LAYOUT
        };
        encode(&scaled, &rows, true, &mut out);
        let expected = [
            1.0, 2.0, 0.0, 0.0, 1.0, 2.0, 2.0, 5.0, 6.0, 1.0, 0.0, 0.0, 2.0, 2.0,
        ];
        for (o, e) in out.iter().zip(expected) {
            assert!((o - e).abs() < 1e-5, "{out:?}");
        }
    }

    /// Policy rows live at x < 0.4, demonstrations at x > 0.6 with a fixed action: separable.
    fn separable(n: usize, expert: bool, rng: &mut impl Rng) -> (Vec<f32>, Vec<u32>, Vec<f32>) {
        let (mut s, mut a, mut s2) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..n {
            let x: f32 = if expert {
                rng.random_range(0.6..1.0)
            } else {
                rng.random_range(0.0..0.4)
            };
            let y: f32 = rng.random();
            s.extend([x, y]);
            a.push(if expert { 1 } else { rng.random_range(0..3) });
            s2.extend([x, (y + 0.1).min(1.0)]);
        }
        (s, a, s2)
    }

    #[test]
    fn trained_on_separable_data_the_discriminators_exceed_95_percent() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let cfg = DiscriminatorConfig {
            lr: 3e-3,
            batch_size: 128,
            epochs: 4,
            ..DiscriminatorConfig::default()
        };
        let pair = DiscriminatorPair::new(&LAYOUT, &cfg, &mut rng);
        let mut trainer = AgentTrainer::new(LAYOUT, pair, &cfg);
        let (ds, da, dn) = separable(1024, true, &mut rng);
        let demos = Rows {
            states: &ds,
            actions: &da,
            next_states: &dn,
        };
        let mut last = UpdateStats::default();
        for _ in 0..5 {
            let (ps, pa, pn) = separable(1024, false, &mut rng);
            let policy = Rows {
                states: &ps,
                actions: &pa,
                next_states: &pn,
            };
            last = trainer.update(&cfg, &policy, &demos, &mut rng);
        }
        assert_eq!(last.gradient_steps, 4 * 8);
        for s in [last.behavior, last.transition] {
            assert!(
                s.accuracy_policy > 0.95 && s.accuracy_expert > 0.95,
                "{s:?}"
            );
        }
        // Held-out rows, scored through the inference path.
        let pair = trainer.pair();
        let mut scorer = Scorer::default();
        for expert in [false, true] {
            let (s, a, n) = separable(500, expert, &mut rng);
            scorer.score(
                &pair,
                &LAYOUT,
                &Rows {
                    states: &s,
                    actions: &a,
                    next_states: &n,
                },
            );
            for logits in [&scorer.behavior_logits, &scorer.transition_logits] {
                let correct = logits.iter().filter(|&&l| (l >= 0.0) == expert).count();
                assert!(
                    correct as f32 / 500.0 > 0.95,
                    "expert = {expert}: {correct}/500"
                );
            }
        }
    }

    /// `P(θ) = λ · mean_k (‖∇ₓf(x̂_k; θ)‖ − 1)²`, computed directly.
    fn penalty(net: &Mlp, x: &[f32], width: usize, weight: f32) -> f64 {
        let pairs = x.len() / width;
        let mut ws = MlpWorkspace::new();
        let mut grads = vec![0.0; net.num_params()];
        let mut gi = vec![0.0; x.len()];
        let _ = net.forward(x, pairs, &mut ws);
        net.backward(&mut ws, &vec![1.0; pairs], &mut grads, Some(&mut gi));
        let sum: f64 = gi
            .chunks(width)
            .map(|g| (g.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>().sqrt() - 1.0).powi(2))
            .sum();
        f64::from(weight) * sum / pairs as f64
    }

    #[test]
    fn gradient_penalty_gradient_matches_finite_differences() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let spec = MlpSpec {
            input: 3,
            hidden: vec![6, 5],
            output: 1,
            activation: pegmarl_nn::Activation::Tanh,
        };
        let mut net = Mlp::new(spec, 1.5, 1.0, &mut rng);
        let x: Vec<f32> = (0..3 * 4).map(|_| rng.random_range(-1.0..1.0)).collect();
        let weight = 10.0;
        let mut grads = vec![0.0; net.num_params()];
        let p = add_penalty_gradient(
            &net,
            &x,
            3,
            weight,
            &mut PenaltyScratch::default(),
            &mut grads,
        );
        assert!((f64::from(p) - penalty(&net, &x, 3, weight)).abs() < 1e-4);
        let delta = 1e-2f32;
        for (j, &grad) in grads.iter().enumerate() {
            let orig = net.params()[j];
            net.params_mut()[j] = orig + delta;
            let plus = penalty(&net, &x, 3, weight);
            net.params_mut()[j] = orig - delta;
            let minus = penalty(&net, &x, 3, weight);
            net.params_mut()[j] = orig;
            let numeric = (plus - minus) / (2.0 * f64::from(delta));
            let analytic = f64::from(grad);
            assert!(
                (numeric - analytic).abs() <= 2e-2 * numeric.abs().max(analytic.abs()) + 2e-3,
                "param {j}: numeric {numeric}, analytic {analytic}"
            );
        }
    }

    #[test]
    fn training_with_gradient_penalty_reports_it_and_stays_finite() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
        let cfg = DiscriminatorConfig {
            lr: 1e-3,
            batch_size: 64,
            gradient_penalty: 10.0,
            ..DiscriminatorConfig::default()
        };
        let pair = DiscriminatorPair::new(&LAYOUT, &cfg, &mut rng);
        let mut trainer = AgentTrainer::new(LAYOUT, pair, &cfg);
        let (ds, da, dn) = separable(256, true, &mut rng);
        let (ps, pa, pn) = separable(256, false, &mut rng);
        let demos = Rows {
            states: &ds,
            actions: &da,
            next_states: &dn,
        };
        let policy = Rows {
            states: &ps,
            actions: &pa,
            next_states: &pn,
        };
        let s = trainer.update(&cfg, &policy, &demos, &mut rng);
        assert!(
            s.behavior.gradient_penalty > 0.0 && s.transition.gradient_penalty > 0.0,
            "{s:?}"
        );
        assert!(trainer.behavior.net.params().iter().all(|v| v.is_finite()));
    }

    #[test]
    fn updates_are_reproducible_from_the_seed() {
        let run = || {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
            let cfg = DiscriminatorConfig::default();
            let pair = DiscriminatorPair::new(&LAYOUT, &cfg, &mut rng);
            let mut trainer = AgentTrainer::new(LAYOUT, pair, &cfg);
            let (ds, da, dn) = separable(100, true, &mut rng);
            let (ps, pa, pn) = separable(100, false, &mut rng);
            let demos = Rows {
                states: &ds,
                actions: &da,
                next_states: &dn,
            };
            let policy = Rows {
                states: &ps,
                actions: &pa,
                next_states: &pn,
            };
            trainer.update(&cfg, &policy, &demos, &mut rng);
            trainer.pair()
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn on_lava_the_transition_discriminator_prefers_the_demonstrated_move_over_the_blocked_one() {
        let set = pegmarl_core::demo::bfs_demo_set("lava-2", 20, 1).unwrap();
        let demos = &set.agents[0];
        let layout = AgentLayout {
            personal_dim: demos.personal_dim,
            num_actions: demos.num_actions as usize,
            encoding: InputEncoding::default(),
        };
        // The policy tried the same moves but another agent was in the way: s' = s.
        let blocked = Rows {
            states: &demos.states,
            actions: &demos.actions,
            next_states: &demos.states,
        };
        let cfg = DiscriminatorConfig {
            lr: 1e-3,
            batch_size: 64,
            epochs: 5,
            ..DiscriminatorConfig::default()
        };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        let pair = DiscriminatorPair::new(&layout, &cfg, &mut rng);
        let mut trainer = AgentTrainer::new(layout, pair, &cfg);
        for _ in 0..8 {
            trainer.update(&cfg, &blocked, &Rows::of_demos(demos), &mut rng);
        }
        let mut scorer = Scorer::default();
        scorer.score(&trainer.pair(), &layout, &Rows::of_demos(demos));
        let demonstrated = scorer.transition_logits.clone();
        let behavior = scorer.behavior_logits.clone();
        scorer.score(&trainer.pair(), &layout, &blocked);
        let higher = demonstrated
            .iter()
            .zip(&scorer.transition_logits)
            .filter(|(d, b)| d > b)
            .count();
        assert_eq!(
            higher,
            demos.rows(),
            "demonstrated transition scored higher on {higher}/{} rows",
            demos.rows()
        );
        // The behavior discriminator sees the same (s, a) in both sets and cannot tell them apart.
        assert_eq!(behavior, scorer.behavior_logits);
    }
}
