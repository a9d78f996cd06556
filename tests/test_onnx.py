"""`edubiped export-policy RUN out.onnx`: the ONNX graph, run by onnxruntime, acts as the torch policy.

The shipped walk policy is exported, then drives the biped env through onnxruntime for 1000
observations (8 agents x 125 decisions); at each one the torch policy's
deterministic action is computed too. Bound: max |Δ| <= 1e-5 (float32 matrix products summed in
another order differ by a few 1e-7). Skips only if the onnx extra is not installed.
"""
import numpy as np
import pytest
from click.testing import CliRunner

from edubiped.cli import main
from edubiped.rl.checkpoints import load_policy, shipped_policy_path
from extras import require

BOUND = 1e-5


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    for module in ("onnx", "onnxscript"):
        require(module, extra="onnx")
    ort = require("onnxruntime", extra="onnx")
    out = tmp_path_factory.mktemp("onnx") / "walk.onnx"
    result = CliRunner().invoke(main, ["export-policy", str(shipped_policy_path("walk")), str(out)])
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in result.output
    return ort, out


def test_onnx_policy_drives_the_env_like_the_torch_policy(exported, record_property):
    from edubiped.envs import BipedVecEnv

    ort, path = exported
    policy = load_policy(shipped_policy_path("walk"))
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["observation"]
    assert [o.name for o in session.get_outputs()] == ["action"]
    meta = session.get_modelmeta().custom_metadata_map
    assert meta["skill"] == "walk" and int(meta["obs_dim"]) == policy.obs_dim and int(meta["act_dim"]) == policy.act_dim

    env = BipedVecEnv(8, config={k: v for k, v in policy.metadata["config"]["env"].items()
                                 if k not in ("skill", "num_agents")}, seed=0)
    obs, _ = env.reset(seed=0)
    worst, seen, ended = 0.0, 0, 0
    while seen < 1000:
        onnx_action = session.run(None, {"observation": obs.astype(np.float32)})[0]
        torch_action = policy.act(obs, deterministic=True)
        assert onnx_action.shape == torch_action.shape == (8, policy.act_dim)
        worst = max(worst, float(np.abs(onnx_action - torch_action).max()))
        seen += len(obs)
        obs, _, terminated, truncated, _ = env.step(onnx_action)
        ended += int(np.sum(terminated | truncated))
    env.close()
    record_property("onnx_max_abs_difference", worst)
    print(f"ONNX vs torch on {seen} observations: max |Δ| = {worst:.3g} (bound {BOUND:g}); {ended} episodes ended")
    assert worst <= BOUND
    assert np.abs(onnx_action).max() <= 1.0  # the clip to [−1, 1] is in the graph


def test_onnx_batch_of_one_and_extreme_observations(exported):
    """One observation at a time (a robot's control loop), and observations far outside the
    training range, where the normaliser's clip at ±c and the action clip decide."""
    ort, path = exported
    policy = load_policy(shipped_policy_path("walk"))
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    for scale in (1.0, 1e3):
        obs = (rng.standard_normal((16, policy.obs_dim)) * scale).astype(np.float32)
        for row in obs[:4]:
            one = session.run(None, {"observation": row[None]})[0][0]
            np.testing.assert_allclose(one, policy.act(row), rtol=0, atol=BOUND)
        np.testing.assert_allclose(session.run(None, {"observation": obs})[0], policy.act(obs), rtol=0, atol=BOUND)


def test_export_by_extension_and_bad_names(tmp_path):
    runner = CliRunner()
    bad = runner.invoke(main, ["export-policy", str(shipped_policy_path("walk")), str(tmp_path / "w.onx")])
    assert bad.exit_code == 2 and ".onnx" in bad.output and "Traceback" not in bad.output
    missing = runner.invoke(main, ["export-policy", "nosuch", str(tmp_path / "w.onnx"), "--results-dir",
                                   str(tmp_path)])
    assert missing.exit_code == 1 and "no run or checkpoint" in missing.output
    assert not (tmp_path / "w.onnx").exists()
