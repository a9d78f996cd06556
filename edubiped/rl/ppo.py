"""A compact Proximal Policy Optimization (PPO) for continuous actions, to read top to bottom.

The algorithm (Schulman et al. 2017, "Proximal Policy Optimization Algorithms"):

1. run the current policy π_θ in ``N`` environments for ``T`` steps each (one *rollout* of
   ``buffer_size = N·T`` transitions);
2. estimate advantages with GAE (Schulman et al. 2016, "High-Dimensional Continuous Control Using
   Generalized Advantage Estimation");
3. for ``num_epoch`` passes over the buffer in random minibatches, maximise the clipped surrogate
   objective plus an entropy bonus and minimise the value error (with ``symmetry_weight`` > 0, plus
   Yu et al. 2018's mirror-symmetry loss: ``symmetry_loss``);
4. repeat until ``max_steps`` environment steps.

Sections below, in order: observation normaliser → networks → GAE → losses → update → a policy's
``Learner`` → rollout → ``PPOTrainer`` (ties it all together, one policy or several, plus ``state_dict``
for checkpoints) → ``TrainedPolicy`` (for ``evaluate`` and ``play``). Implementation details follow "The 37 implementation details of PPO"
(Huang et al., ICLR blog track 2022; cited below as "37 details #k") and CleanRL's
``ppo_continuous_action.py``, with one deliberate difference: we bootstrap from V(final observation) when
an episode is *truncated* by a time limit, and only treat *termination* as the end of the return.

Symbols: s_t state, a_t action, r_t reward, d_t = 1 if the episode terminated at step t, γ discount
(``gamma``), λ GAE parameter (``lambd``), ε clip range (``epsilon``), β entropy weight (``beta``).
"""
import copy
import math
import time

import numpy as np
import torch
from torch import nn

# ================================================================================================
# Observation normalisation (Table 1 "Normalize: True"; 37 details, continuous #4)
# ================================================================================================


class RunningObsNormalizer:
    """Running mean and variance of observations; ``normalize(o) = clip((o − μ) / √(σ² + 1e-8), ±c)``.

    Statistics are merged batch by batch with the parallel algorithm of Chan et al. (1979):
    for a batch of ``m`` samples with mean ``μ_b`` and variance ``σ²_b``, and ``δ = μ_b − μ``,
    ``μ ← μ + δ·m/(n+m)`` and ``M2 ← M2 + m·σ²_b + δ²·n·m/(n+m)``. They are kept in float64 so that
    millions of updates do not drift. We freeze them during a rollout and its update, and merge the
    rollout's observations afterwards, so every transition in one update is seen through the same lens.
    """

    def __init__(self, obs_dim, clip=10.0, enabled=True):
        self.enabled = enabled
        self.clip = clip
        self.mean = torch.zeros(obs_dim, dtype=torch.float64)
        self.var = torch.ones(obs_dim, dtype=torch.float64)
        self.count = 1e-4  # a tiny prior count avoids dividing by zero before the first update
        self._refresh()

    def _refresh(self):
        # float32 copies used on the hot path
        self._mean32 = self.mean.float()
        self._inv_std32 = (1.0 / torch.sqrt(self.var + 1e-8)).float()

    def update(self, batch):
        """Merge a batch of raw observations, shape (..., obs_dim)."""
        if not self.enabled:
            return
        batch = batch.reshape(-1, batch.shape[-1]).double()
        batch_count = batch.shape[0]
        batch_mean = batch.mean(0)
        batch_var = batch.var(0, unbiased=False)
        delta = batch_mean - self.mean
        total = self.count + batch_count
        self.mean = self.mean + delta * batch_count / total
        m2 = self.var * self.count + batch_var * batch_count + delta**2 * self.count * batch_count / total
        self.var = m2 / total
        self.count = total
        self._refresh()

    def normalize(self, obs):
        """float32 tensor in, float32 tensor out (clipped to ±clip: 37 details, continuous #5)."""
        if not self.enabled:
            return obs
        return ((obs - self._mean32) * self._inv_std32).clamp_(-self.clip, self.clip)

    def state_dict(self):
        return {"mean": self.mean.clone(), "var": self.var.clone(), "count": float(self.count),
                "clip": float(self.clip), "enabled": bool(self.enabled)}

    def load_state_dict(self, state):
        self.mean = state["mean"].double().clone()
        self.var = state["var"].double().clone()
        self.count = float(state["count"])
        self.clip = float(state["clip"])
        self.enabled = bool(state["enabled"])
        self._refresh()


# ================================================================================================
# Networks: separate actor and critic MLPs, Gaussian policy with a state-independent log-std
# ================================================================================================

def _tanh_by_sigmoid(x):
    """tanh x = 2σ(2x) − 1, every step after 2x in place on that copy (the same bits as σ out of
    place, one 1,024 × 256 tensor fewer to allocate: 176-217 µs a call against 265-446, side by side,
    2 threads, AMD EPYC family 26)."""
    return (x * 2.0).sigmoid_().mul_(2.0).sub_(1.0)


class _TanhFunction(torch.autograd.Function):
    """tanh x = 2σ(2x) − 1 forward, d tanh / dx = 1 − tanh² backward."""

    @staticmethod
    def forward(ctx, x):
        y = _tanh_by_sigmoid(x)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, grad):
        (y,) = ctx.saved_tensors
        return torch.ops.aten.tanh_backward(grad, y)


class Tanh(nn.Module):
    """tanh as 2σ(2x) − 1: the same function as ``torch.tanh`` to within 2·10⁻⁷ (float32), 3.8x faster
    on the CPU. torch's float32 tanh took 478 µs on a 1,024 × 256 batch (2 threads, AMD EPYC family
    26), 15% of the PPO update of walk.toml; this form 127 µs (docs/performance.md, "Training")."""

    def forward(self, x):
        if not (torch.is_grad_enabled() and x.requires_grad):  # a rollout's pass: the same sum, no autograd node
            return _tanh_by_sigmoid(x)
        return _TanhFunction.apply(x)


ACTIVATIONS = {"tanh": Tanh, "relu": nn.ReLU, "elu": nn.ELU, "silu": nn.SiLU}


def layer_init(layer, gain):
    """Orthogonal weights, zero bias (37 details #2: orthogonal init keeps activations well scaled)."""
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


def make_mlp(in_dim, out_dim, num_layers, hidden_units, activation, out_gain):
    """``num_layers`` hidden layers of ``hidden_units`` (gain √2), then a linear head (gain ``out_gain``)."""
    layers, width = [], in_dim
    for _ in range(num_layers):
        layers += [layer_init(nn.Linear(width, hidden_units), math.sqrt(2)), ACTIVATIONS[activation]()]
        width = hidden_units
    layers.append(layer_init(nn.Linear(width, out_dim), out_gain))
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """π_θ(a|s) = N(μ_θ(s), diag(σ²)) with σ = exp(log_std) independent of s, and V_φ(s).

    Actor and critic share nothing (37 details, continuous #1: separate networks), so the value loss
    cannot disturb the policy features. The policy head starts at gain 0.01, so initial actions are
    ≈ N(0, σ²) for every state; the value head at gain 1 (37 details #2).
    """

    def __init__(self, obs_dim, act_dim, num_layers=3, hidden_units=512, activation="tanh", init_log_std=0.0):
        super().__init__()
        self.actor_mean = make_mlp(obs_dim, act_dim, num_layers, hidden_units, activation, out_gain=0.01)
        self.critic = make_mlp(obs_dim, 1, num_layers, hidden_units, activation, out_gain=1.0)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(init_log_std)))

    def value(self, obs):
        return self.critic(obs).squeeze(-1)

    def distribution(self, obs, mean=None):
        """π_θ(·|obs); ``mean``: μ_θ(obs) where the caller has it already (one actor pass, not two)."""
        mean = self.actor_mean(obs) if mean is None else mean
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))


# ================================================================================================
# Generalised Advantage Estimation
# ================================================================================================


def compute_gae(rewards, values, next_values, terminated, segment_ends, gamma, lambd):
    """Advantages and value targets with GAE (Schulman et al. 2016, eq. 16), all tensors of shape (T, N).

    ``next_values[t]`` is V(s_{t+1}) of the state *after* step t in the same episode: the value of the
    next stored observation, or of ``info["final_obs"]`` when the episode was truncated at step t.
    ``terminated[t]`` (d_t) zeroes the bootstrap: after a real termination there is no future reward.
    ``segment_ends[t]`` stops the backward recursion: true at termination, truncation, a time-horizon
    cut and the last step of the rollout (the next stored observation belongs to another segment)::

        δ_t = r_t + γ V(s_{t+1}) (1 − d_t) − V(s_t)
        A_t = δ_t + γ λ (1 − e_t) A_{t+1}          e_t = segment_ends[t]
        R_t = A_t + V(s_t)                         (the target of the value function)

    Truncation is therefore *not* termination: δ_t still contains γ V(final_obs) (Pardo et al. 2018,
    "Time Limits in Reinforcement Learning").
    """
    T = rewards.shape[0]
    not_terminated = 1.0 - terminated.float()
    continues = 1.0 - segment_ends.float()
    deltas = rewards + gamma * next_values * not_terminated - values
    advantages = torch.zeros_like(rewards)
    next_advantage = torch.zeros_like(rewards[0])
    for t in reversed(range(T)):  # one vectorised step per time index, all agents at once
        next_advantage = deltas[t] + gamma * lambd * continues[t] * next_advantage
        advantages[t] = next_advantage
    return advantages, advantages + values


# ================================================================================================
# Losses
# ================================================================================================


def ppo_losses(model, obs, actions, old_log_probs, advantages, returns, old_values,
               clip_epsilon=0.2, clip_value_loss=True, normalize_advantage=True, mean=None):
    """The three PPO terms for one minibatch, plus diagnostics. Returns a dict of tensors.

    With ratio ρ_t(θ) = π_θ(a_t|s_t) / π_θold(a_t|s_t) and advantage Â_t:

    - policy loss (negated clipped surrogate, Schulman 2017 eq. 7):
      ``L_clip = −E[min(ρ_t Â_t, clip(ρ_t, 1−ε, 1+ε) Â_t)]``
    - value loss: ``L_V = ½ E[(V_φ(s_t) − R_t)²]``; if clipped (37 details #9),
      ``½ E[max((V − R)², (V_old + clip(V − V_old, −ε, ε) − R)²)]``
    - entropy: ``H = E[Σ_i ½ log(2πe σ_i²)]`` of the diagonal Gaussian (to be *maximised*).

    Diagnostics: ``approx_kl`` = E[(ρ − 1) − log ρ] (an unbiased, always ≥ 0 estimator of
    KL(π_old‖π), 37 details #12) and ``clip_fraction`` = share of samples with |ρ − 1| > ε.
    ``mean``: the actor's μ_θ(obs) where the caller computed it already (the mirror loss reads it too).
    """
    # without a mean any model with distribution(obs) will do (the exercises give their own)
    dist = model.distribution(obs) if mean is None else model.distribution(obs, mean)
    log_probs = dist.log_prob(actions).sum(-1)  # independent action dimensions: log-probs add up
    entropy = dist.entropy().sum(-1).mean()
    log_ratio = log_probs - old_log_probs
    ratio = log_ratio.exp()

    if normalize_advantage:  # per-minibatch normalisation (37 details #7): scale-free policy step
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    surrogate = ratio * advantages
    clipped_surrogate = ratio.clamp(1.0 - clip_epsilon, 1.0 + clip_epsilon) * advantages
    policy_loss = -torch.min(surrogate, clipped_surrogate).mean()  # pessimistic bound (eq. 7)

    values = model.value(obs)
    if clip_value_loss:
        clipped_values = old_values + (values - old_values).clamp(-clip_epsilon, clip_epsilon)
        value_loss = 0.5 * torch.max((values - returns) ** 2, (clipped_values - returns) ** 2).mean()
    else:
        value_loss = 0.5 * ((values - returns) ** 2).mean()

    with torch.no_grad():
        approx_kl = ((ratio - 1.0) - log_ratio).mean()
        clip_fraction = ((ratio - 1.0).abs() > clip_epsilon).float().mean()
    return {"policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy,
            "approx_kl": approx_kl, "clip_fraction": clip_fraction}


def symmetry_loss(model, obs, mirrored_obs, action_perm, action_sign, mean=None):
    """The mirror-symmetry loss of Yu, Turk and Liu 2018 ("Learning Symmetric and Low-Energy
    Locomotion", ACM TOG 37(4)), without its weight w:

        L_sym = E_s ‖μ(s) − Ψa(μ(Ψo(s)))‖²

    μ the policy mean (``model.actor_mean``), Ψo the observation's mirror map and Ψa the action's,
    Ψa(x) = ``action_sign * x[..., action_perm]`` (``edubiped.rl.symmetry``). The squared norm sums over
    the action dimensions, the expectation is the mean over the minibatch. ``obs`` are the normalised
    observations the policy reads; ``mirrored_obs`` the normaliser's view of the mirrored *raw*
    observations, normalise(Ψo(raw s)): the normaliser's running mean is not mirror-symmetric, so
    mirroring a normalised observation would be wrong. The gradient flows through both μ(s) and
    μ(Ψo(s)), as in Yu et al. ``mean``: μ(s) where the caller has it (the PPO losses' own).
    """
    mean = model.actor_mean(obs) if mean is None else mean
    mirrored_mean = action_sign * model.actor_mean(mirrored_obs)[..., action_perm]
    return ((mean - mirrored_mean) ** 2).sum(-1).mean()


# ================================================================================================
# Update
# ================================================================================================


def ppo_update(model, optimizer, batch, num_epoch=3, batch_size=2048, clip_epsilon=0.2, beta=5e-3,
               value_loss_coef=0.5, max_grad_norm=0.5, clip_value_loss=True, normalize_advantage=True,
               generator=None, symmetry_weight=0.0, action_mirror=None):
    """``num_epoch`` passes of minibatch gradient descent on ``L = L_clip + c_V L_V − β H``
    (``+ w L_sym`` with ``symmetry_weight`` w > 0: ``symmetry_loss``; then ``batch`` also holds
    ``mirrored_obs`` and ``action_mirror`` is Ψa's (perm, sign). With w = 0 nothing of it runs).

    ``batch``: dict of flat tensors (``obs``, ``actions``, ``log_probs``, ``advantages``, ``returns``,
    ``values``), all on the model's device. Each epoch draws a fresh permutation of the whole buffer
    (37 details #6: minibatches without replacement) from ``generator`` (reproducible). Gradients are
    clipped to a global norm of ``max_grad_norm`` (37 details #11). A non-finite loss or gradient stops
    the update *before* the optimiser step, so the weights stay the last good ones.

    Returns a dict of floats averaged over minibatches, with ``nan_stopped`` = 1.0 if it stopped.
    """
    size = batch["obs"].shape[0]
    device = batch["obs"].device
    totals, count = {}, 0
    nan_stopped = False
    parameters = [p for group in optimizer.param_groups for p in group["params"]]
    keys = ("obs", "actions", "log_probs", "advantages", "returns", "values") + \
        (("mirrored_obs",) if symmetry_weight > 0.0 else ())
    for _ in range(num_epoch):
        permutation = torch.randperm(size, generator=generator).to(device)
        minibatches = list(permutation.split(batch_size))
        if len(minibatches) > 1 and len(minibatches[-1]) < 2:  # one sample has no advantage std (NaN, which
            minibatches[-2:] = [torch.cat(minibatches[-2:])]  # stopped the update): it joins the one before
        for index in minibatches:
            # the rows of the minibatch, batch[key][index] (index_select: the same values, 7x faster
            # on the CPU for rows of 120 floats, 8 µs against 54-78 µs for 1,024 of 20,480)
            rows = {key: batch[key].index_select(0, index) for key in keys}
            obs = rows["obs"]
            # μ(s) once for both losses that read it: the actor's forward and backward pass of the
            # minibatch once, not twice (the update 25% faster on walk.toml's shapes)
            mean = model.actor_mean(obs) if symmetry_weight > 0.0 else None
            terms = ppo_losses(model, obs, rows["actions"], rows["log_probs"], rows["advantages"],
                               rows["returns"], rows["values"], clip_epsilon, clip_value_loss,
                               normalize_advantage, mean)
            loss = terms["policy_loss"] + value_loss_coef * terms["value_loss"] - beta * terms["entropy"]
            if symmetry_weight > 0.0:
                terms["symmetry_loss"] = symmetry_loss(model, obs, rows["mirrored_obs"], *action_mirror, mean=mean)
                loss = loss + symmetry_weight * terms["symmetry_loss"]
            if not torch.isfinite(loss):
                nan_stopped = True
                break
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = nn.utils.clip_grad_norm_(parameters, max_grad_norm)
            if not torch.isfinite(grad_norm):
                optimizer.zero_grad(set_to_none=True)
                nan_stopped = True
                break
            optimizer.step()
            terms["loss"] = loss
            terms["grad_norm"] = grad_norm
            for key, value in terms.items():
                totals[key] = totals.get(key, 0.0) + float(value.detach())
            count += 1
        if nan_stopped:
            break
    stats = {key: value / max(count, 1) for key, value in totals.items()}
    stats["nan_stopped"] = float(nan_stopped)
    return stats


def scheduled_log_std(ppo, env_steps):
    """log σ of the exploration noise after ``env_steps`` env steps, or None where σ is learned.

    ``log_std_schedule = "learned"`` (the default): σ = exp(log_std) is a parameter PPO trains (with
    the entropy bonus β, Table 1's 5e-3, it barely moves: 0.37 to 0.33 in 6M steps on the walk).
    ``"linear"``: log σ = l_0 + (l_1 - l_0) · min(n / N, 1), from ``init_log_std`` l_0 to
    ``final_log_std`` l_1 over ``max_steps`` N, and not trained: wide noise to find a motion, narrow
    noise later so that training episodes look like the deterministic policy's.

    >>> scheduled_log_std({"log_std_schedule": "linear", "init_log_std": -1.0, "final_log_std": -2.0,
    ...                    "max_steps": 100}, 50)
    -1.5
    """
    if ppo.get("log_std_schedule", "learned") != "linear":
        return None
    share = min(env_steps / ppo["max_steps"], 1.0)
    return ppo["init_log_std"] + (ppo["final_log_std"] - ppo["init_log_std"]) * share


def apply_log_std_schedule(models, ppo, env_steps):
    """Set every model's log σ to ``scheduled_log_std`` (nothing where σ is learned)."""
    log_std = scheduled_log_std(ppo, env_steps)
    if log_std is not None:
        with torch.no_grad():
            for model in models:
                model.log_std.fill_(log_std)


def explained_variance(predictions, targets):
    """1 − Var(R − V) / Var(R): 1 is a perfect critic, 0 is no better than a constant, < 0 is worse."""
    var_targets = targets.var()
    if var_targets <= 0:
        return float("nan")
    return float(1.0 - (targets - predictions).var() / var_targets)


# ================================================================================================
# One policy's learner: its networks, optimiser, normaliser and return scale
# ================================================================================================


def make_adam(parameters, learning_rate, eps):
    """Adam whose step is one fused kernel over every parameter (``fused=True``) where this torch has
    it (CPU since torch 2.4): the same update, a walk.toml round 4-7% faster on 2 CPU cores than
    Adam's loop over the parameters (docs/performance.md, "Training"); else the plain loop."""
    parameters = list(parameters)
    try:
        return torch.optim.Adam(parameters, lr=learning_rate, eps=eps, fused=True)
    except (RuntimeError, TypeError):  # no fused kernel for this device or torch version
        return torch.optim.Adam(parameters, lr=learning_rate, eps=eps)


class Learner:
    """One policy's PPO state: actor-critic, Adam, observation normaliser, return scale, counters.

    A run has one learner per policy: a single-skill run one, a multi-skill run one per skill (or one
    shared by every skill). ``ppo`` is its resolved ``[ppo]`` table; ``device`` is where its *update*
    runs, while rollouts always run on a CPU copy (``rollout_model``: small batches are faster on the
    CPU than over PCIe). ``prefix`` starts its metrics columns ("" alone, ``"walk/"`` beside others).
    """

    def __init__(self, name, obs_dim, act_dim, ppo, device="cpu", prefix=""):
        self.name, self.ppo, self.device, self.prefix = name, dict(ppo), torch.device(device), prefix
        self.model = ActorCritic(obs_dim, act_dim, ppo["num_layers"], ppo["hidden_units"], ppo["activation"],
                                 ppo["init_log_std"]).to(self.device)
        if scheduled_log_std(ppo, 0) is not None:  # σ follows the schedule: not a trained parameter
            self.model.log_std.requires_grad_(False)
        self.rollout_model = self.model if self.device.type == "cpu" else copy.deepcopy(self.model).cpu()
        # Adam eps 1e-5 instead of 1e-8 (37 details #3, as in the OpenAI baselines)
        self.optimizer = make_adam(self.model.parameters(), ppo["learning_rate"], ppo["adam_eps"])
        self.normalizer = RunningObsNormalizer(obs_dim, ppo["obs_clip"], ppo["normalize"])
        self.return_stats = RunningObsNormalizer(1, clip=10.0, enabled=ppo["normalize_reward"])
        self.env_steps = 0  # steps this policy has learned from
        self.updates = 0

    def learning_rate(self, env_steps, max_steps):
        """The learning rate of the round after ``env_steps``: linear decay to 0 over the run's
        ``max_steps`` (37 details #4), or constant; times min(1, (env_steps + buffer_size) / W) over
        the first W = ``learning_rate_warmup`` env steps (the first round at buffer_size / W of it).

        The warm-up is for a run that starts from a trained policy: a fresh Adam takes steps of
        about the learning rate in every weight from its first update on, where the trained
        policy's run had brought it down to 0, and with σ narrow (0.08) that moved the walk's
        actions by a KL of 10.9 in the first round of its fine-tune (docs/results.md)."""
        lr = self.ppo["learning_rate"]
        if self.ppo["learning_rate_schedule"] == "linear":
            lr *= max(1.0 - env_steps / max_steps, 0.0)
        warmup = self.ppo.get("learning_rate_warmup", 0)
        if warmup > 0:
            lr *= min(1.0, (env_steps + self.ppo["buffer_size"]) / warmup)
        return lr

    def sync_rollout_model(self):
        if self.rollout_model is not self.model:
            self.rollout_model.load_state_dict({k: v.cpu() for k, v in self.model.state_dict().items()})

    def state_dict(self):
        return {"model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                "normalizer": self.normalizer.state_dict(), "return_stats": self.return_stats.state_dict(),
                "env_steps": self.env_steps, "updates": self.updates, "ppo": self.ppo}

    def load_state_dict(self, state, weights_only=False):
        """Restore a policy; ``weights_only`` restores its weights and normaliser, not its optimiser."""
        self.model.load_state_dict(state["model"])
        self.sync_rollout_model()
        self.normalizer.load_state_dict(state["normalizer"])
        if weights_only:
            return
        self.optimizer.load_state_dict(state["optimizer"])
        self.return_stats.load_state_dict(state["return_stats"])
        self.env_steps, self.updates = int(state["env_steps"]), int(state["updates"])


# ================================================================================================
# Rollout
# ================================================================================================


@torch.no_grad()
def batched_values(model, obs, chunk=8192):
    """V(obs) in large chunks: one big matrix product is much faster than many small ones."""
    return torch.cat([model.value(part) for part in obs.split(chunk)]) if obs.shape[0] else obs.new_zeros(0)


class RolloutState:
    """What carries over from one rollout to the next: the last raw observation, per-agent
    time-horizon counters, the running discounted returns (for reward scaling) and, per agent, the
    policy that acts for it (``owner``: all 0 with one policy)."""

    def __init__(self, obs, num_envs):
        self.obs = obs  # np.float32 (N, obs_dim), raw (un-normalised)
        self.segment_length = np.zeros(num_envs, dtype=np.int64)
        self.discounted_return = np.zeros(num_envs, dtype=np.float64)  # for reward scaling
        self.owner = np.zeros(num_envs, dtype=np.int64)


@torch.no_grad()
def collect_rollout(env, policies, state, num_steps, time_horizon, generator, gamma=0.995, steering=None):
    """Run ``num_steps`` steps in every agent of ``env``, agent k acting with ``policies[owner_k]``
    (``state.owner``); return the (T, N) grid as a dict of tensors.

    Rollouts are on the CPU in float32 under ``no_grad``; only the actors run per step, one forward pass
    per policy in play (never one per agent), and each critic afterwards in one batched pass over the
    steps its policy took. Actions are sampled from N(μ, σ²) and *stored unclipped* (their
    log-probability must match the sample), but clipped to the action space [−1, 1] before
    ``env.step`` (37 details, continuous #3).

    ``time_horizon``: a per-agent segment is cut after this many steps (ML-Agents' time_horizon) and
    bootstrapped like a truncation; counters continue across rollouts and reset at episode ends.

    ``steering`` (optional) may, after each step, change what agents are asked to do and hand them to
    another policy, without a reset (a multi-skill run's controller, ``edubiped.rl.multiskill``):
    ``steering.after_step(done, info)`` returns the observation to act on next and the mask of agents
    whose observation it changed; ``steering.owners()`` the policy of each agent. A hand-over ends the
    segment of the policy left as a truncation: its V(s_{t+1}) is its own value of the state it left,
    as it saw it. Wherever V(s_{t+1}) is not the value of the next stored observation by the same
    policy (a truncation's ``info["final_obs"]``, a changed or handed-over agent), the observation is
    kept in ``bootstrap_obs`` (flat index t·N + k in ``bootstrap_index``).

    ``discounted_returns`` (returned, shape (T, N)) is the running G_t = r_t + γ G_{t−1}, reset at
    episode ends and hand-overs: its standard deviation is what reward scaling divides by (37 details,
    continuous #6).
    """
    N = env.num_envs
    obs_dim = state.obs.shape[1]
    act_dim = policies[0].rollout_model.log_std.shape[0]
    # The grid is written step by step into NumPy arrays, which the returned tensors share
    # (torch.from_numpy): a row of 16 observations written through NumPy takes 0.75 µs, through
    # torch indexing 3.1 µs, and a round of the walk writes some 10,000 rows (about 25 ms saved).
    raw_obs, means, actions = (np.zeros((num_steps, N, width), np.float32) for width in (obs_dim, act_dim, act_dim))
    rewards = np.zeros((num_steps, N), np.float32)
    owners = np.zeros((num_steps, N), np.int64)
    terminated, segment_ends = np.zeros((num_steps, N), bool), np.zeros((num_steps, N), bool)
    discounted_returns = np.zeros((num_steps, N))
    forward_velocity = np.zeros((num_steps, N))
    bootstrap_obs, bootstrap_index = [], []  # V(s_{t+1}) of these, by the policy that acted at t
    stds = [policy.rollout_model.log_std.exp() for policy in policies]
    term_sums, episode_returns, episode_lengths = {}, [], []
    falls = 0

    for t in range(num_steps):
        obs = torch.from_numpy(state.obs)
        raw_obs[t] = state.obs
        owner = state.owner.copy()
        owners[t] = owner
        noise = torch.randn((N, act_dim), generator=generator)
        in_play = np.unique(owner) if steering is not None else (0,)  # without steering every agent is policy 0's
        if len(in_play) == 1:  # every agent with one policy: one pass, no gathers
            policy = policies[in_play[0]]
            mean = policy.rollout_model.actor_mean(policy.normalizer.normalize(obs))
            action = mean + stds[in_play[0]] * noise
        else:
            mean, action = torch.zeros(N, act_dim), torch.zeros(N, act_dim)
            for p in in_play:
                rows = torch.from_numpy(np.flatnonzero(owner == p))
                policy = policies[p]
                mean[rows] = policy.rollout_model.actor_mean(policy.normalizer.normalize(obs[rows]))
                action[rows] = mean[rows] + stds[p] * noise[rows]
        means[t] = mean.numpy()
        actions[t] = action.numpy()
        next_obs, reward, term, trunc, info = env.step(action.clamp(-1.0, 1.0).numpy())
        rewards[t] = reward
        term = np.asarray(term, dtype=bool)
        trunc = np.asarray(trunc, dtype=bool) & ~term
        done = term | trunc
        terminated[t] = term
        next_obs = np.asarray(next_obs, dtype=np.float32)
        changed = handed_over = np.zeros(N, dtype=bool)
        if steering is not None:  # new commands or skills, maybe another policy: no reset
            state.obs, changed = steering.after_step(done, info)
            state.owner = steering.owners()
            handed_over = state.owner != owner
        else:
            state.obs = next_obs
        state.discounted_return = state.discounted_return * gamma + np.asarray(reward, dtype=np.float64)
        discounted_returns[t] = state.discounted_return
        state.discounted_return[done | handed_over] = 0.0

        state.segment_length += 1
        horizon_cut = state.segment_length >= time_horizon
        ended = done | handed_over | horizon_cut
        segment_ends[t] = ended
        state.segment_length[ended] = 0
        # bootstrap truncated episodes from V(final_obs), not from the reset obs; changed agents from
        # s_{t+1} as the policy that acted saw it
        bootstrap = trunc | ((changed | handed_over) & ~term)
        if bootstrap.any():
            rows = np.flatnonzero(bootstrap)
            seen = next_obs[rows]
            if trunc.any():
                seen = np.where(trunc[rows, None], np.asarray(info["final_obs"], dtype=np.float32)[rows], seen)
            bootstrap_obs.append(seen)
            bootstrap_index.append(t * N + rows)

        for name, value in info.get("reward_terms", {}).items():  # summed per agent; over agents at the end
            if name in term_sums:
                term_sums[name] += value
            else:
                term_sums[name] = np.array(value, dtype=np.float64)
        if "_episode" in info and np.any(info["_episode"]):
            mask = np.asarray(info["_episode"], dtype=bool)
            episode_returns.extend(np.asarray(info["episode"]["r"])[mask].tolist())
            episode_lengths.extend(np.asarray(info["episode"]["l"])[mask].tolist())
        if "fell" in info:
            falls += int(np.sum(info["fell"]))
        if "pelvis_velocity" in info:
            forward_velocity[t] = info["pelvis_velocity"][:, 0]

    raw_obs, means, actions, rewards, owners, terminated, segment_ends = (
        torch.from_numpy(a) for a in (raw_obs, means, actions, rewards, owners, terminated, segment_ends))
    segment_ends[-1] = True  # the rollout ends every segment: bootstrap from V(s_T)
    grid = {"raw_obs": raw_obs, "actions": actions, "rewards": rewards, "owner": owners,
            "terminated": terminated, "segment_ends": segment_ends,
            "bootstrap_obs": torch.from_numpy(np.concatenate(bootstrap_obs)) if bootstrap_obs
            else raw_obs.new_zeros(0, obs_dim),
            "bootstrap_index": torch.from_numpy(np.concatenate(bootstrap_index)) if bootstrap_index
            else torch.zeros(0, dtype=torch.long),
            "last_obs": torch.from_numpy(state.obs.copy()), "last_owner": torch.from_numpy(owners[-1].numpy().copy()),
            "discounted_returns": torch.from_numpy(discounted_returns)}
    grid["log_probs"], grid["values"], grid["next_values"] = values_of_rollout(policies, grid, means, stds)
    count = num_steps * N
    has_speed = "pelvis_velocity" in info
    grid.update({
        "reward_terms": {name: float(np.sum(total)) / count for name, total in term_sums.items()},
        "episode_returns": episode_returns, "episode_lengths": episode_lengths, "falls": falls,
        "mean_forward_speed": float(np.mean(forward_velocity.mean(axis=1))) if has_speed else float("nan"),
    })
    return grid


def values_of_rollout(policies, grid, means, stds):
    """log π(a_t|s_t), V(s_t) and V(s_{t+1}) of a rollout's (T, N) grid, each step by the policy that
    acted: one critic pass per policy over its steps, the observation after the last step and its
    ``bootstrap_obs``. V(s_{t+1}) within a segment is the value of the next stored observation."""
    raw_obs, actions, owner = grid["raw_obs"], grid["actions"], grid["owner"]
    T, N, obs_dim = raw_obs.shape
    flat_obs, flat_owner = raw_obs.reshape(T * N, obs_dim), owner.reshape(-1)
    log_probs, values, last_values = torch.zeros(T, N), torch.zeros(T * N), torch.zeros(N)
    boot_owner = flat_owner[grid["bootstrap_index"]]
    boot_values = torch.zeros(len(grid["bootstrap_index"]))
    single = bool(torch.all(flat_owner == flat_owner[0])) and bool(torch.all(grid["last_owner"] == flat_owner[0]))
    for p, policy in enumerate(policies):
        if single:  # every step by one policy: whole tensors, in the order of the grid
            if p != int(flat_owner[0]):
                continue
            rows, last, boot = slice(None), slice(None), slice(None)
            log_probs = torch.distributions.Normal(means, stds[p]).log_prob(actions).sum(-1)
        else:
            rows, last, boot = flat_owner == p, grid["last_owner"] == p, boot_owner == p
            if not (rows.any() or last.any()):
                continue
            step_rows = owner == p
            log_probs[step_rows] = torch.distributions.Normal(means[step_rows], stds[p]).log_prob(
                actions[step_rows]).sum(-1)
        norm = policy.normalizer.normalize
        stored = norm(flat_obs[rows])
        extra = norm(torch.cat([grid["last_obs"][last], grid["bootstrap_obs"][boot]]))
        out = batched_values(policy.rollout_model, torch.cat([stored, extra]))
        n_rows, n_last = stored.shape[0], extra.shape[0] - grid["bootstrap_obs"][boot].shape[0]
        values[rows], last_values[last] = out[:n_rows], out[n_rows: n_rows + n_last]
        boot_values[boot] = out[n_rows + n_last:]
    values = values.reshape(T, N)
    next_values = torch.cat([values[1:], last_values[None]], 0)  # V(s_{t+1}) within the segment
    next_values.reshape(-1)[grid["bootstrap_index"]] = boot_values  # a view: writes land in next_values
    return log_probs, values, next_values


def scaled_rewards(policies, grid):
    """The rewards of a rollout, each scaled (never shifted) by the std of its policy's discounted
    return, merged with this rollout's (``normalize_reward``), so value targets are O(1) whatever the
    reward scale and the clipped value and gradient steps make sense; clipped to ±10."""
    rewards, owner = grid["rewards"].clone(), grid["owner"]
    first = int(owner.reshape(-1)[0])
    single = bool(torch.all(owner == first))  # one policy: the whole grid, in one piece
    for p, policy in enumerate(policies):
        mask = (slice(None) if p == first else None) if single else owner == p
        if not policy.ppo["normalize_reward"] or mask is None or not rewards[mask].numel():
            continue
        policy.return_stats.update(grid["discounted_returns"][mask].reshape(-1, 1))
        scale = 1.0 / math.sqrt(float(policy.return_stats.var[0]) + 1e-8)
        rewards[mask] = (rewards[mask] * scale).clamp(-10.0, 10.0)
    return rewards


def update_policy(policy, grid, p, advantages, returns, learning_rate, generator, mirror=None):
    """PPO on the steps policy ``p`` took in a rollout (only those), then its normaliser merges their
    observations (its statistics were frozen until now: every transition of one update is seen through
    the same lens). Returns its metrics columns (``policy.prefix`` + name).
    ``mirror``: the env's mirror maps, for a policy with ``symmetry_weight`` > 0."""
    T, N, obs_dim = grid["raw_obs"].shape
    flat_owner = grid["owner"].reshape(-1)
    rows = slice(None) if bool(torch.all(flat_owner == p)) else flat_owner == p
    flat = lambda x: x.reshape(T * N, *x.shape[2:])[rows]
    raw_obs = flat(grid["raw_obs"])
    count = raw_obs.shape[0]
    if count == 0:  # not in play this round
        return {policy.prefix + "learned_steps": 0} if policy.prefix else {}
    for group in policy.optimizer.param_groups:
        group["lr"] = learning_rate
    ppo, device = policy.ppo, policy.device
    to = lambda x: x.to(device)
    batch = {"obs": to(policy.normalizer.normalize(raw_obs)), "actions": to(flat(grid["actions"])),
             "log_probs": to(flat(grid["log_probs"])), "advantages": to(flat(advantages)),
             "returns": to(flat(returns)), "values": to(flat(grid["values"]))}
    symmetry, weight = {}, float(ppo.get("symmetry_weight", 0.0))
    if weight > 0.0:  # mirror the raw observations, then the same (frozen) normaliser
        batch["mirrored_obs"] = to(policy.normalizer.normalize(mirror.mirror_observations(raw_obs)))
        symmetry = {"symmetry_weight": weight, "action_mirror": mirror.action(device)}
    policy.model.train()
    stats = ppo_update(policy.model, policy.optimizer, batch, ppo["num_epoch"], min(ppo["batch_size"], count),
                       ppo["epsilon"], ppo["beta"], ppo["value_loss_coef"], ppo["max_grad_norm"],
                       ppo["clip_value_loss"], ppo["normalize_advantage"], generator, **symmetry)
    policy.model.eval()
    policy.sync_rollout_model()
    policy.normalizer.update(raw_obs)  # for the next rollout
    policy.env_steps += count
    policy.updates += 1
    columns = {"learning_rate": learning_rate}
    for name in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "grad_norm"):
        columns[name] = stats.get(name, float("nan"))
    columns.update(explained_variance=explained_variance(flat(grid["values"]), flat(returns)),
                   action_std=float(policy.model.log_std.detach().exp().mean()), nan_stopped=stats["nan_stopped"])
    if weight > 0.0:  # a column only in runs that use the term
        columns["symmetry_loss"] = stats.get("symmetry_loss", float("nan"))
    if policy.prefix:  # beside other policies: how much it learned from
        columns.update(learned_steps=count, updates=policy.updates)
    return {policy.prefix + name: value for name, value in columns.items()}


# ================================================================================================
# Trainer: one object holding everything that a checkpoint must restore
# ================================================================================================


class PPOTrainer:
    """Owns the env, the policies' learners, the RNG, the rollout state and the step counters: a run
    of one policy, or of several (``policies``: {name: its [ppo] table}; then ``steering`` says which
    acts for each agent, ``edubiped.rl.multiskill``). ``ppo`` is the resolved ``[ppo]`` table; its
    ``gamma``, ``lambd``, ``buffer_size``, ``time_horizon`` and ``max_steps`` are the run's, one for
    every policy. A round collects ``buffer_size`` env steps per policy in play, then each of them
    updates on its own steps.

    ``mirror``: the env's mirror maps for Yu et al. 2018's mirror-symmetry loss (``symmetry_weight``
    > 0): ``mirror_observations(raw_obs)`` and ``action(device)`` -> (perm, sign) of Ψa (the biped's:
    ``edubiped.rl.symmetry.symmetry_maps``). PPO itself knows no env.
    """

    def __init__(self, env, ppo, seed=0, device="cpu", rollout_threads=None, mirror=None, policies=None,
                 steering=None):
        self.env = env
        # Rollout matrices are tiny (N × 512): a second thread helps little and competes with the env.
        self.rollout_threads = rollout_threads
        self.ppo = dict(ppo)
        self.obs_dim = int(env.single_observation_space.shape[0])
        self.act_dim = int(env.single_action_space.shape[0])
        self.num_envs = int(env.num_envs)
        # T steps per agent per round and policy in play; the effective buffer is T·N (≤ buffer_size)
        self.steps_per_agent = max(1, ppo["buffer_size"] // self.num_envs)
        self.steps_per_update = self.steps_per_agent * self.num_envs

        torch.manual_seed(seed)  # network initialisation
        np.random.seed(seed)  # in case an env or user code draws from numpy's global RNG
        self.generator = torch.Generator().manual_seed(seed)  # action noise and minibatch order
        tables = policies or {"policy": ppo}
        self.names = tuple(tables)
        self.policies = [Learner(name, self.obs_dim, self.act_dim, table, device,
                                 prefix=f"{name}/" if steering is not None else "") for name, table in tables.items()]
        if mirror is None and any(p.ppo.get("symmetry_weight", 0.0) > 0.0 for p in self.policies):
            raise ValueError("ppo.symmetry_weight > 0 needs the env's mirror maps: PPOTrainer(..., mirror=...)")
        self.symmetry = mirror if any(p.ppo.get("symmetry_weight", 0.0) > 0.0 for p in self.policies) else None
        self.steering = steering
        obs, _ = env.reset(seed=seed)
        self.state = RolloutState(np.asarray(obs, dtype=np.float32), self.num_envs)
        if steering is not None:
            self.state.obs = steering.start(seed)
            self.state.owner = steering.owners()
        self.env_steps = 0
        self.updates = 0
        self.best_return = -float("inf")
        self.interrupted = None

    @property
    def model(self):
        """The actor-critic of a run with one policy."""
        if len(self.policies) != 1:
            raise AttributeError(f"this run has {len(self.policies)} policies: trainer.policies[i].model")
        return self.policies[0].model

    def learning_rate(self, policy=None):
        """A policy's (the first's by default) learning rate for the round after ``env_steps``."""
        return (policy or self.policies[0]).learning_rate(self.env_steps, self.ppo["max_steps"])

    def done(self):
        return self.env_steps >= self.ppo["max_steps"]

    def collect(self, num_steps):
        """``num_steps`` steps of every agent (``collect_rollout``), with what the steering kept of them."""
        grid = collect_rollout(self.env, self.policies, self.state, num_steps, self.ppo["time_horizon"],
                               self.generator, self.ppo["gamma"], self.steering)
        if self.steering is not None:
            self.steering.end_round(grid)
        return grid

    def train_one_update(self):
        """One round: a rollout, then every policy with steps in it updates on its own steps; returns
        the metrics row (a dict of numbers). The counters move once every policy has updated (a Ctrl-C
        before leaves them, and latest.pt, at the last whole round)."""
        ppo = self.ppo
        start = time.perf_counter()
        in_play = 1
        if self.steering is not None:  # the skills of this round (the setup's schedule)
            in_play, obs = self.steering.start_round(self.env_steps)
            if obs is not None:
                self.state.obs = obs
            self.state.owner = self.steering.owners()
        for policy in self.policies:  # σ over the run's steps, as the learning rate
            policy.rollout_model.eval()
            apply_log_std_schedule({policy.model, policy.rollout_model}, {**policy.ppo, "max_steps": ppo["max_steps"]},
                                   self.env_steps)
        num_steps = max(1, ppo["buffer_size"] * in_play // self.num_envs)
        update_threads = torch.get_num_threads()
        if self.rollout_threads:
            torch.set_num_threads(min(self.rollout_threads, update_threads))
        grid = self.collect(num_steps)
        torch.set_num_threads(update_threads)
        grid["scaled_rewards"] = scaled_rewards(self.policies, grid)
        advantages, returns = compute_gae(grid["scaled_rewards"], grid["values"], grid["next_values"],
                                          grid["terminated"], grid["segment_ends"], ppo["gamma"], ppo["lambd"])
        rollout_seconds = time.perf_counter() - start

        start = time.perf_counter()
        columns = {}
        for p, policy in enumerate(self.policies):
            columns.update(update_policy(policy, grid, p, advantages, returns, self.learning_rate(policy),
                                         self.generator, self.symmetry))
        update_seconds = time.perf_counter() - start

        steps = num_steps * self.num_envs
        self.env_steps += steps
        self.updates += 1
        episodes = grid["episode_returns"]
        row = {
            "update": self.updates,
            "env_steps": self.env_steps,
            "episodes": len(episodes),
            "mean_return": float(np.mean(episodes)) if episodes else float("nan"),
            "mean_length": float(np.mean(grid["episode_lengths"])) if episodes else float("nan"),
            "falls": grid["falls"],
            "mean_forward_speed": grid["mean_forward_speed"],
            "mean_reward": float(grid["rewards"].mean()),
        }
        if self.steering is not None:
            row.update(self.steering.round_columns(grid))
        row.update(columns)
        row.update(rollout_seconds=rollout_seconds, update_seconds=update_seconds,
                   steps_per_second=steps / (rollout_seconds + update_seconds))
        for name, value in grid["reward_terms"].items():
            row[f"reward/{name}"] = value
        return row

    # -- checkpoint state: plain Python types and tensors only (loadable with weights_only=True) --
    def state_dict(self):
        return {
            "policies": {policy.name: policy.state_dict() for policy in self.policies},
            "steering": numpy_to_tensors(self.steering.state_dict()) if self.steering is not None else None,
            "env_state": numpy_to_tensors(self.env.get_state()) if hasattr(self.env, "get_state") else None,
            "generator": self.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
            "last_obs": torch.from_numpy(self.state.obs.copy()),
            "segment_length": torch.from_numpy(self.state.segment_length.copy()),
            "discounted_return": torch.from_numpy(self.state.discounted_return.copy()),
            "env_steps": self.env_steps,
            "updates": self.updates,
            "best_return": self.best_return,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "num_envs": self.num_envs,
        }

    def load_state_dict(self, state, weights_only=False):
        """Restore a checkpoint (``edubiped.rl.checkpoints``' format, every policy by name);
        ``weights_only`` restores the policies' weights and normalisers but restarts everything else."""
        missing = sorted(set(self.names) - set(state["policies"]))
        if missing:
            raise ValueError(f"the checkpoint has no policy for {missing}; it holds {sorted(state['policies'])}")
        for policy in self.policies:
            policy.load_state_dict(state["policies"][policy.name], weights_only)
        if weights_only:
            return
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        self.env_steps = int(state["env_steps"])
        self.updates = int(state["updates"])
        self.best_return = float(state["best_return"])
        if self.steering is not None and state.get("steering") is not None:
            self.steering.load_state_dict(tensors_to_numpy(state["steering"]))
        same_agents = int(state.get("num_envs", -1)) == self.num_envs
        if state.get("env_state") is not None and hasattr(self.env, "set_state") and same_agents:
            self.env.set_state(tensors_to_numpy(state["env_state"]))
            self.state.obs = state["last_obs"].numpy().copy()
            self.state.segment_length = state["segment_length"].numpy().copy()
            self.state.discounted_return = state["discounted_return"].numpy().copy()
        # else: the env cannot be restored, so episodes restart from the fresh reset in __init__
        if self.steering is not None:
            self.state.owner = self.steering.owners()


def numpy_to_tensors(tree):
    """Recursively replace numpy arrays with ``{"__ndarray__": tensor}`` (weights_only-safe)."""
    if isinstance(tree, np.ndarray):
        return {"__ndarray__": torch.from_numpy(np.ascontiguousarray(tree).copy())}
    if isinstance(tree, np.generic):
        return tree.item()
    if isinstance(tree, dict):
        return {k: numpy_to_tensors(v) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return [numpy_to_tensors(v) for v in tree]
    return tree


def tensors_to_numpy(tree):
    """Inverse of :func:`numpy_to_tensors`."""
    if isinstance(tree, dict):
        if set(tree) == {"__ndarray__"}:
            return tree["__ndarray__"].numpy().copy()
        return {k: tensors_to_numpy(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [tensors_to_numpy(v) for v in tree]
    return tree


# ================================================================================================
# A trained policy, for evaluate and play
# ================================================================================================


class TrainedPolicy:
    """Normaliser + actor from a checkpoint. ``act(obs, deterministic)`` maps raw observations
    (obs_dim,) or (N, obs_dim) to actions in [−1, 1]; ``metadata`` has ``skill``, ``obs_dim``, ...
    """

    def __init__(self, model, normalizer, metadata, seed=0, fit_observation=None):
        self.model = model.eval()
        # fit_observation(obs, obs_dim): an observation of another size made to fit (a policy trained
        # without a part of the observation, e.g. the biped's gait clock), or None: sizes must match
        self.fit_observation = fit_observation
        self.normalizer = normalizer
        self.metadata = dict(metadata)
        self.skill = self.metadata.get("skill")
        self.obs_dim = self.metadata["obs_dim"]
        self.act_dim = self.metadata["act_dim"]
        self.generator = torch.Generator().manual_seed(seed)

    @torch.no_grad()
    def act(self, obs, deterministic=True):
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape[-1] != self.obs_dim and self.fit_observation is not None:
            obs = self.fit_observation(obs, self.obs_dim)
        single = obs.ndim == 1
        x = self.normalizer.normalize(torch.from_numpy(obs.reshape(-1, self.obs_dim)))
        action = self.model.actor_mean(x)
        if not deterministic:
            action = action + self.model.log_std.exp() * torch.randn(action.shape, generator=self.generator)
        action = action.clamp(-1.0, 1.0).numpy()
        return action[0] if single else action
