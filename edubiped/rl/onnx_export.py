"""A trained policy as one ONNX file: raw observation in, deterministic action out.

For running a policy where there is no torch: onnxruntime in Python, C++, C#, a web page
(onnxruntime-web), Unity's inference engine. The graph is ``TrainedPolicy.act(obs, deterministic=True)``
with the observation normaliser folded in, in float32::

    x = clip((o − μ) ⊙ s, −c, c)      μ, s = 1/√(σ² + 1e-8): the normaliser's frozen statistics, c its clip
    a = clip(μ_θ(x), −1, 1)          μ_θ: the actor's mean (the policy's deterministic action)

o: the raw observation, shape (batch, obs_dim), input ``observation``; a: the action in [−1, 1],
shape (batch, act_dim), output ``action``; the batch size is free. The model's metadata holds
``skill``, ``obs_dim``, ``act_dim``, ``env_steps``, the source checkpoint, ``gait_period`` and
``env_config``: the env keys the policy needs beyond the defaults, as JSON (its gait clock and how its
cadence follows the speed, and a turn rate of 0 for a policy that observes one:
``edubiped.rl.checkpoints.env_config``), so ``gymnasium.make(..., config=json.loads(...))`` builds
its env. The stochastic part
(σ = exp(log_std)) is not exported: sampling is for training.

The exporter is torch's (``torch.onnx.export(..., dynamo=True)``), which needs ``onnx`` and
``onnxscript``; running it needs ``onnxruntime``: ``pip install -e ".[onnx]"``.
"""
import contextlib
import importlib.util
import io
import json
import logging
import warnings

import torch
from torch import nn

from edubiped.files import atomic_write
from edubiped.rl.checkpoints import CheckpointError, env_config, gait_period, load_policy

INPUT, OUTPUT = "observation", "action"
NEEDED = ("onnx", "onnxscript")


class DeterministicPolicy(nn.Module):
    """``TrainedPolicy.act(obs, deterministic=True)`` as a torch module (module docstring)."""

    def __init__(self, policy):
        super().__init__()
        normalizer = policy.normalizer
        self.actor_mean = policy.model.actor_mean
        self.normalize = bool(normalizer.enabled)
        # the float32 copies TrainedPolicy itself uses, so both compute the same numbers
        self.register_buffer("obs_mean", normalizer._mean32.clone())
        self.register_buffer("obs_inv_std", normalizer._inv_std32.clone())
        self.clip = float(normalizer.clip)

    def forward(self, observation):
        x = observation
        if self.normalize:
            x = ((x - self.obs_mean) * self.obs_inv_std).clamp(-self.clip, self.clip)
        return self.actor_mean(x).clamp(-1.0, 1.0)


def export_onnx(path_or_run, out_path, checkpoint="best", results_dir="results", skill=None):
    """Write the deterministic policy of a run (folder, run id or ``.pt``; of a multi-skill run, the
    policy of ``skill``) to ``out_path`` as ONNX, atomically; returns its size in bytes."""
    policy = load_policy(path_or_run, checkpoint, results_dir, skill=skill)
    missing = [name for name in NEEDED if importlib.util.find_spec(name) is None]
    if missing:
        raise CheckpointError(f"exporting to ONNX needs {' and '.join(missing)}: pip install -e \".[onnx]\"")
    module = DeterministicPolicy(policy).eval()
    example = torch.zeros(2, policy.obs_dim)
    batch = torch.export.Dim("batch", min=1)
    with _quiet():
        program = torch.onnx.export(module, (example,), input_names=[INPUT], output_names=[OUTPUT],
                                    dynamic_shapes={"observation": {0: batch}}, dynamo=True,
                                    external_data=False, verbose=False)
    proto = program.model_proto
    proto.doc_string = __doc__.split("\n\n")[1]
    metadata = {"skill": policy.skill, "obs_dim": policy.obs_dim, "act_dim": policy.act_dim,
                "env_steps": policy.metadata["env_steps"], "source": policy.metadata["path"],
                "gait_period": gait_period(policy), "env_config": json.dumps(env_config(policy)),
                "producer": "edubiped export-policy"}
    for key, value in metadata.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, str(value)
    data = proto.SerializeToString()

    def write(tmp):
        with open(tmp, "wb") as f:
            f.write(data)

    atomic_write(out_path, write)
    return len(data)


@contextlib.contextmanager
def _quiet():
    """The exporter narrates each stage on stdout, warns that torchvision's ops are absent (through
    logging) and passes on torch.export's deprecation notices; none concerns a policy, so all are
    kept off the user's terminal (errors still raise)."""
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            warnings.simplefilter("ignore", DeprecationWarning)
            yield
    finally:
        logger.setLevel(level)
