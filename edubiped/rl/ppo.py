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

Sections below, in order: observation normaliser → networks → GAE → losses → update → rollout →
``PPOTrainer`` (ties it all together, plus ``state_dict`` for checkpoints) → ``TrainedPolicy`` (for
``evaluate`` and ``play``). Implementation details follow "The 37 implementation details of PPO"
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

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "silu": nn.SiLU}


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

    def distribution(self, obs):
        mean = self.actor_mean(obs)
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
               clip_epsilon=0.2, clip_value_loss=True, normalize_advantage=True):
    """The three PPO terms for one minibatch, plus diagnostics. Returns a dict of tensors.

    With ratio ρ_t(θ) = π_θ(a_t|s_t) / π_θold(a_t|s_t) and advantage Â_t:

    - policy loss (negated clipped surrogate, Schulman 2017 eq. 7):
      ``L_clip = −E[min(ρ_t Â_t, clip(ρ_t, 1−ε, 1+ε) Â_t)]``
    - value loss: ``L_V = ½ E[(V_φ(s_t) − R_t)²]``; if clipped (37 details #9),
      ``½ E[max((V − R)², (V_old + clip(V − V_old, −ε, ε) − R)²)]``
    - entropy: ``H = E[Σ_i ½ log(2πe σ_i²)]`` of the diagonal Gaussian (to be *maximised*).

    Diagnostics: ``approx_kl`` = E[(ρ − 1) − log ρ] (an unbiased, always ≥ 0 estimator of
    KL(π_old‖π), 37 details #12) and ``clip_fraction`` = share of samples with |ρ − 1| > ε.
    """
    dist = model.distribution(obs)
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


def symmetry_loss(model, obs, mirrored_obs, action_perm, action_sign):
    """The mirror-symmetry loss of Yu, Turk and Liu 2018 ("Learning Symmetric and Low-Energy
    Locomotion", ACM TOG 37(4)), without its weight w:

        L_sym = E_s ‖μ(s) − Ψa(μ(Ψo(s)))‖²

    μ the policy mean (``model.actor_mean``), Ψo the observation's mirror map and Ψa the action's,
    Ψa(x) = ``action_sign * x[..., action_perm]`` (``edubiped.rl.symmetry``). The squared norm sums over
    the action dimensions, the expectation is the mean over the minibatch. ``obs`` are the normalised
    observations the policy reads; ``mirrored_obs`` the normaliser's view of the mirrored *raw*
    observations, normalise(Ψo(raw s)): the normaliser's running mean is not mirror-symmetric, so
    mirroring a normalised observation would be wrong. The gradient flows through both μ(s) and
    μ(Ψo(s)), as in Yu et al.
    """
    mean = model.actor_mean(obs)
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
    for _ in range(num_epoch):
        permutation = torch.randperm(size, generator=generator).to(device)
        for index in permutation.split(batch_size):
            terms = ppo_losses(model, batch["obs"][index], batch["actions"][index],
                               batch["log_probs"][index], batch["advantages"][index],
                               batch["returns"][index], batch["values"][index],
                               clip_epsilon, clip_value_loss, normalize_advantage)
            loss = terms["policy_loss"] + value_loss_coef * terms["value_loss"] - beta * terms["entropy"]
            if symmetry_weight > 0.0:
                terms["symmetry_loss"] = symmetry_loss(model, batch["obs"][index], batch["mirrored_obs"][index],
                                                       *action_mirror)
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
# Rollout
# ================================================================================================


@torch.no_grad()
def batched_values(model, obs, chunk=8192):
    """V(obs) in large chunks: one big matrix product is much faster than many small ones."""
    return torch.cat([model.value(part) for part in obs.split(chunk)]) if obs.shape[0] else obs.new_zeros(0)


class RolloutState:
    """What carries over from one rollout to the next: the last raw observation, per-agent
    time-horizon counters, and the env's running episode returns we report."""

    def __init__(self, obs, num_envs):
        self.obs = obs  # np.float32 (N, obs_dim), raw (un-normalised)
        self.segment_length = np.zeros(num_envs, dtype=np.int64)
        self.discounted_return = np.zeros(num_envs, dtype=np.float64)  # for reward scaling


@torch.no_grad()
def collect_rollout(env, model, normalizer, state, num_steps, time_horizon, generator, gamma=0.995):
    """Run the policy for ``num_steps`` steps in every agent of ``env``; return a dict of tensors.

    Rollouts are on the CPU in float32 under ``no_grad``; only the actor runs per step (the critic is
    evaluated afterwards in one batched pass). Actions are sampled from N(μ, σ²) and *stored unclipped*
    (their log-probability must match the sample), but clipped to the action space [−1, 1] before
    ``env.step`` (37 details, continuous #3).

    ``time_horizon``: a per-agent segment is cut after this many steps (ML-Agents' time_horizon) and
    bootstrapped like a truncation; counters continue across rollouts and reset at episode ends.

    ``discounted_returns`` (returned, shape (T, N)) is the running G_t = r_t + γ G_{t−1}, reset at
    episode ends: its standard deviation is what reward scaling divides by (37 details, continuous #6).
    """
    N = env.num_envs
    obs_dim = state.obs.shape[1]
    act_dim = model.log_std.shape[0]
    raw_obs = torch.zeros(num_steps, N, obs_dim)
    means = torch.zeros(num_steps, N, act_dim)
    actions = torch.zeros(num_steps, N, act_dim)
    rewards = torch.zeros(num_steps, N)
    terminated = torch.zeros(num_steps, N, dtype=torch.bool)
    segment_ends = torch.zeros(num_steps, N, dtype=torch.bool)
    discounted_returns = np.zeros((num_steps, N))
    truncated_final_obs, truncated_index = [], []  # (obs of ended episode, flat index t*N + i)
    std = model.log_std.exp()
    term_sums, episode_returns, episode_lengths = {}, [], []
    falls = 0
    speeds = []

    for t in range(num_steps):
        obs = torch.from_numpy(state.obs)
        raw_obs[t] = obs
        mean = model.actor_mean(normalizer.normalize(obs))
        action = mean + std * torch.randn(mean.shape, generator=generator)
        means[t] = mean
        actions[t] = action
        next_obs, reward, term, trunc, info = env.step(action.clamp(-1.0, 1.0).numpy())
        rewards[t] = torch.from_numpy(np.asarray(reward, dtype=np.float32))
        term = np.asarray(term, dtype=bool)
        trunc = np.asarray(trunc, dtype=bool) & ~term
        terminated[t] = torch.from_numpy(term)
        state.discounted_return = state.discounted_return * gamma + np.asarray(reward, dtype=np.float64)
        discounted_returns[t] = state.discounted_return
        state.discounted_return[term | trunc] = 0.0

        state.segment_length += 1
        horizon_cut = state.segment_length >= time_horizon
        ended = term | trunc | horizon_cut
        segment_ends[t] = torch.from_numpy(ended)
        state.segment_length[ended] = 0
        if trunc.any():  # bootstrap truncated episodes from V(final_obs), not from the reset obs
            rows = np.flatnonzero(trunc)
            truncated_final_obs.append(np.asarray(info["final_obs"])[rows].astype(np.float32))
            truncated_index.append(t * N + rows)

        for name, value in info.get("reward_terms", {}).items():
            term_sums[name] = term_sums.get(name, 0.0) + float(np.sum(value))
        if "_episode" in info and np.any(info["_episode"]):
            mask = np.asarray(info["_episode"], dtype=bool)
            episode_returns.extend(np.asarray(info["episode"]["r"])[mask].tolist())
            episode_lengths.extend(np.asarray(info["episode"]["l"])[mask].tolist())
        if "fell" in info:
            falls += int(np.sum(info["fell"]))
        if "pelvis_velocity" in info:
            speeds.append(float(np.mean(np.asarray(info["pelvis_velocity"])[:, 0])))
        state.obs = np.asarray(next_obs, dtype=np.float32)

    segment_ends[-1] = True  # the rollout ends every segment: bootstrap from V(s_T)
    obs = normalizer.normalize(raw_obs.reshape(-1, obs_dim))
    log_probs = torch.distributions.Normal(means, std).log_prob(actions).sum(-1)
    # One critic pass over: all stored observations, the observation after the last step, and the
    # final observations of truncated episodes.
    extra = [torch.from_numpy(state.obs)] + [torch.from_numpy(o) for o in truncated_final_obs]
    all_values = batched_values(model, torch.cat([obs, normalizer.normalize(torch.cat(extra))]))
    values = all_values[: num_steps * N].reshape(num_steps, N)
    last_values = all_values[num_steps * N: num_steps * N + N]
    next_values = torch.cat([values[1:], last_values[None]], 0)  # V(s_{t+1}) within the segment
    if truncated_index:
        flat = next_values.reshape(-1)  # a view: writes land in next_values
        flat[torch.from_numpy(np.concatenate(truncated_index))] = all_values[num_steps * N + N:]
    count = num_steps * N
    return {
        "raw_obs": raw_obs, "obs": obs.reshape(num_steps, N, obs_dim), "actions": actions,
        "log_probs": log_probs, "rewards": rewards, "values": values, "next_values": next_values,
        "terminated": terminated, "segment_ends": segment_ends,
        "reward_terms": {name: total / count for name, total in term_sums.items()},
        "episode_returns": episode_returns, "episode_lengths": episode_lengths,
        "discounted_returns": torch.from_numpy(discounted_returns),
        "falls": falls, "mean_forward_speed": float(np.mean(speeds)) if speeds else float("nan"),
    }


# ================================================================================================
# Trainer: one object holding everything that a checkpoint must restore
# ================================================================================================


class PPOTrainer:
    """Owns the env, the model, the optimiser, the normaliser, the RNG and the step counters.

    ``ppo`` is the resolved ``[ppo]`` config table. ``device`` is where the *update* runs; rollouts
    always run on a CPU copy of the model (small batches are faster on the CPU than over PCIe).
    """

    def __init__(self, env, ppo, seed=0, device="cpu", rollout_threads=None, mirror=None):
        self.env = env
        # Rollout matrices are tiny (N × 512): a second thread helps little and competes with the env.
        self.rollout_threads = rollout_threads
        self.ppo = dict(ppo)
        self.device = torch.device(device)
        self.obs_dim = int(env.single_observation_space.shape[0])
        self.act_dim = int(env.single_action_space.shape[0])
        self.num_envs = int(env.num_envs)
        # T steps per agent per rollout; the effective buffer is T·N (≤ buffer_size)
        self.steps_per_agent = max(1, ppo["buffer_size"] // self.num_envs)
        self.steps_per_update = self.steps_per_agent * self.num_envs

        torch.manual_seed(seed)  # network initialisation
        np.random.seed(seed)  # in case an env or user code draws from numpy's global RNG
        self.generator = torch.Generator().manual_seed(seed)  # action noise and minibatch order
        self.model = ActorCritic(self.obs_dim, self.act_dim, ppo["num_layers"], ppo["hidden_units"],
                                 ppo["activation"], ppo["init_log_std"]).to(self.device)
        if scheduled_log_std(ppo, 0) is not None:  # σ follows the schedule: not a trained parameter
            self.model.log_std.requires_grad_(False)
        self.rollout_model = self.model if self.device.type == "cpu" else copy.deepcopy(self.model).cpu()
        # Adam eps 1e-5 instead of 1e-8 (37 details #3, as in the OpenAI baselines)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=ppo["learning_rate"], eps=ppo["adam_eps"])
        self.normalizer = RunningObsNormalizer(self.obs_dim, ppo["obs_clip"], ppo["normalize"])
        self.return_stats = RunningObsNormalizer(1, clip=10.0, enabled=ppo["normalize_reward"])
        # The mirror-symmetry loss (Yu et al. 2018), off by default, needs the env's mirror maps, handed
        # in as ``mirror``: ``mirror_observations(raw_obs)`` and ``action(device)`` -> (perm, sign) of Ψa
        # (the biped's: ``edubiped.rl.symmetry.symmetry_maps``).
        self.symmetry_weight = float(ppo.get("symmetry_weight", 0.0))
        if self.symmetry_weight > 0.0 and mirror is None:
            raise ValueError("ppo.symmetry_weight > 0 needs the env's mirror maps: PPOTrainer(..., mirror=...)")
        self.symmetry = mirror if self.symmetry_weight > 0.0 else None
        obs, _ = env.reset(seed=seed)
        self.state = RolloutState(np.asarray(obs, dtype=np.float32), self.num_envs)
        self.env_steps = 0
        self.updates = 0
        self.best_return = -float("inf")

    def learning_rate(self):
        """Linear decay to 0 over ``max_steps`` (37 details #4), or constant."""
        lr = self.ppo["learning_rate"]
        if self.ppo["learning_rate_schedule"] == "linear":
            lr *= max(1.0 - self.env_steps / self.ppo["max_steps"], 0.0)
        return lr

    def done(self):
        return self.env_steps >= self.ppo["max_steps"]

    def train_one_update(self):
        """One rollout and one PPO update; returns the metrics row (a dict of numbers)."""
        ppo = self.ppo
        start = time.perf_counter()
        self.rollout_model.eval()
        apply_log_std_schedule({self.model, self.rollout_model}, ppo, self.env_steps)
        update_threads = torch.get_num_threads()
        if self.rollout_threads:
            torch.set_num_threads(min(self.rollout_threads, update_threads))
        rollout = collect_rollout(self.env, self.rollout_model, self.normalizer, self.state,
                                  self.steps_per_agent, ppo["time_horizon"], self.generator, ppo["gamma"])
        torch.set_num_threads(update_threads)
        rewards = rollout["rewards"]
        if ppo["normalize_reward"]:
            # Scale (never shift) rewards by the std of the discounted return, so value targets are
            # O(1) whatever the reward scale; the clipped value/gradient steps then make sense.
            self.return_stats.update(rollout["discounted_returns"].reshape(-1, 1))
            scale = 1.0 / math.sqrt(float(self.return_stats.var[0]) + 1e-8)
            rewards = (rewards * scale).clamp(-10.0, 10.0)
        advantages, returns = compute_gae(rewards, rollout["values"], rollout["next_values"],
                                          rollout["terminated"], rollout["segment_ends"],
                                          ppo["gamma"], ppo["lambd"])
        rollout_seconds = time.perf_counter() - start

        start = time.perf_counter()
        lr = self.learning_rate()
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        to = lambda x: x.reshape(self.steps_per_update, *x.shape[2:]).to(self.device)  # flatten (T, N)
        batch = {"obs": to(rollout["obs"]), "actions": to(rollout["actions"]),
                 "log_probs": to(rollout["log_probs"]), "advantages": to(advantages),
                 "returns": to(returns), "values": to(rollout["values"])}
        symmetry = {}
        if self.symmetry is not None:  # mirror the raw observations, then the same (frozen) normaliser
            batch["mirrored_obs"] = to(self.normalizer.normalize(self.symmetry.mirror_observations(rollout["raw_obs"])))
            symmetry = {"symmetry_weight": self.symmetry_weight, "action_mirror": self.symmetry.action(self.device)}
        self.model.train()
        stats = ppo_update(self.model, self.optimizer, batch, ppo["num_epoch"], ppo["batch_size"],
                           ppo["epsilon"], ppo["beta"], ppo["value_loss_coef"], ppo["max_grad_norm"],
                           ppo["clip_value_loss"], ppo["normalize_advantage"], self.generator, **symmetry)
        if self.rollout_model is not self.model:
            self.rollout_model.load_state_dict({k: v.cpu() for k, v in self.model.state_dict().items()})
        self.normalizer.update(rollout["raw_obs"])  # for the next rollout (stats frozen until now)
        update_seconds = time.perf_counter() - start

        self.env_steps += self.steps_per_update
        self.updates += 1
        episodes = rollout["episode_returns"]
        row = {
            "update": self.updates,
            "env_steps": self.env_steps,
            "episodes": len(episodes),
            "mean_return": float(np.mean(episodes)) if episodes else float("nan"),
            "mean_length": float(np.mean(rollout["episode_lengths"])) if episodes else float("nan"),
            "falls": rollout["falls"],
            "mean_forward_speed": rollout["mean_forward_speed"],
            "mean_reward": float(rollout["rewards"].mean()),
            "learning_rate": lr,
            "policy_loss": stats.get("policy_loss", float("nan")),
            "value_loss": stats.get("value_loss", float("nan")),
            "entropy": stats.get("entropy", float("nan")),
            "approx_kl": stats.get("approx_kl", float("nan")),
            "clip_fraction": stats.get("clip_fraction", float("nan")),
            "grad_norm": stats.get("grad_norm", float("nan")),
            "explained_variance": explained_variance(rollout["values"].reshape(-1), returns.reshape(-1)),
            "action_std": float(self.model.log_std.detach().exp().mean()),
            "nan_stopped": stats["nan_stopped"],
            "rollout_seconds": rollout_seconds,
            "update_seconds": update_seconds,
            "steps_per_second": self.steps_per_update / (rollout_seconds + update_seconds),
        }
        if self.symmetry is not None:  # a column only in runs that use the term
            row["symmetry_loss"] = stats.get("symmetry_loss", float("nan"))
        for name, value in rollout["reward_terms"].items():
            row[f"reward/{name}"] = value
        return row

    # -- checkpoint state: plain Python types and tensors only (loadable with weights_only=True) --
    def state_dict(self):
        env_state = None
        if hasattr(self.env, "get_state"):
            env_state = numpy_to_tensors(self.env.get_state())
        return {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "normalizer": self.normalizer.state_dict(),
            "return_stats": self.return_stats.state_dict(),
            "discounted_return": torch.from_numpy(self.state.discounted_return.copy()),
            "generator": self.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
            "env_state": env_state,
            "last_obs": torch.from_numpy(self.state.obs.copy()),
            "segment_length": torch.from_numpy(self.state.segment_length.copy()),
            "env_steps": self.env_steps,
            "updates": self.updates,
            "best_return": self.best_return,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "num_envs": self.num_envs,
        }

    def load_state_dict(self, state, weights_only=False):
        """Restore a checkpoint; ``weights_only`` restores model and normaliser but restarts counters."""
        self.model.load_state_dict(state["model"])
        if self.rollout_model is not self.model:
            self.rollout_model.load_state_dict(state["model"])
        self.normalizer.load_state_dict(state["normalizer"])
        if weights_only:
            return
        self.optimizer.load_state_dict(state["optimizer"])
        self.return_stats.load_state_dict(state["return_stats"])
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        self.env_steps = int(state["env_steps"])
        self.updates = int(state["updates"])
        self.best_return = float(state["best_return"])
        same_agents = int(state.get("num_envs", -1)) == self.num_envs
        if state.get("env_state") is not None and hasattr(self.env, "set_state") and same_agents:
            self.env.set_state(tensors_to_numpy(state["env_state"]))
            self.state.obs = state["last_obs"].numpy().copy()
            self.state.segment_length = state["segment_length"].numpy().copy()
            self.state.discounted_return = state["discounted_return"].numpy().copy()
        # else: the env cannot be restored, so episodes restart from the fresh reset in __init__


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
