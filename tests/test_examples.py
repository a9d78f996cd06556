"""The runnable scripts in examples/, in their quick modes: what each prints or writes is checked
(numbers in the range the physics allows, files of the right kind, size and frame count), not only
that it exits 0. Every script in examples/ has a test here, a --quick mode, and a docstring that says
how to run it."""
import ast
import csv
import pathlib
import re
import subprocess
import sys

import pytest

from extras import require

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"
NUMBER = r"([-+]?\d+(?:\.\d+)?)"
#: Each script's test below; a new script needs one (test_every_script_is_tested).
TESTED = {"drop_biped.py", "pd_step_response.py", "train_stand_quickly.py", "walk_with_the_shipped_policy.py",
          "push_the_walker.py", "assisted_and_alone.py", "does_the_help_hold_it_up.py", "walk_backwards.py",
          "train_your_own_walker.py", "how_still_is_the_stand.py"}


def run(script, *args, expect_failure=False):
    result = subprocess.run([sys.executable, str(EXAMPLES / script), *map(str, args)], capture_output=True,
                            text=True, timeout=300)
    if expect_failure:
        assert result.returncode != 0, result.stdout[-2000:]
        return result.stderr
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip()
    return result.stdout


def numbers(pattern, text):
    """The numbers of ``pattern``'s groups (NUMBER) in its first match in ``text``, as floats."""
    match = re.search(pattern, text)
    assert match, f"no line like {pattern!r} in:\n{text}"
    return [float(group) for group in match.groups()]


def committed_scripts():
    """examples/*.py as git tracks them (a script being written, not yet added, is not held to this);
    every file there when this is no git clone."""
    try:
        listed = subprocess.run(["git", "ls-files", "*.py"], cwd=EXAMPLES, capture_output=True, text=True,
                                timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        listed = None
    if listed is None or listed.returncode != 0:
        return {path.name for path in EXAMPLES.glob("*.py")}
    return {pathlib.Path(name).name for name in listed.stdout.split()}


def test_every_script_is_tested_and_says_how_to_run_it():
    scripts = committed_scripts()
    assert scripts == TESTED, f"untested: {sorted(scripts - TESTED)}; gone: {sorted(TESTED - scripts)}"
    for name in sorted(scripts):
        source = (EXAMPLES / name).read_text(encoding="utf-8")
        docstring = ast.get_docstring(ast.parse(source))
        assert docstring and f"python examples/{name}" in docstring, f"{name}: no docstring with its command"
        assert '"--quick"' in source and "--quick" in docstring, f"{name}: no --quick mode, or its docstring does not say it"


# ----- (1) the biped dropped on the ground ------------------------------------------------------------
def test_drop_biped_lands_and_rests_on_its_feet():
    out = run("drop_biped.py", "--quick")
    rows = [line.split() for line in out.splitlines() if re.match(r"\s*\d+\.\d+\s", line)]
    assert len(rows) == 12, out  # 0.5 s, a line every 40 ms
    force = [float(row[2]) for row in rows]
    assert force[0] == 0.0 and max(force) > 1.05, out  # in the air at first, then the impact
    landed, rest_z, rest_force, before, after, taken = numbers(
        rf"landed by t = {NUMBER} s, pelvis at rest at z = {NUMBER} m, ground force / weight {NUMBER}, "
        rf"energy {NUMBER} J -> {NUMBER} J \({NUMBER} J", out)
    assert 0.05 < landed < 0.2  # a 5 cm fall takes 0.10 s
    assert 0.85 < rest_z < 1.0 and abs(rest_force - 1.0) < 0.01  # standing, the ground carries the weight
    assert 0.0 < taken < 0.2 * before and abs(before - after - taken) < 0.11


def test_drop_biped_records_a_gif(tmp_path):
    require("pyvista")
    from edubiped.render import headless

    reason = headless.offscreen_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    imageio = require("imageio.v3")
    gif, png = tmp_path / "drop.gif", tmp_path / "drop.png"
    out = run("drop_biped.py", "--quick", "--gif", gif, "--png", png)
    assert "13 frames of 160 x 120" in out and "3 frames side by side" in out, out
    frames = imageio.imread(gif)
    assert frames.shape[:3] == (13, 120, 160)  # the first pose and one frame per 40 ms line
    assert frames[0].std() > 10 and (frames[0] != frames[3]).any(), "blank or frozen frames"
    strip = imageio.imread(png)
    assert strip.shape[:2] == (120, 3 * 160 + 2 * 4)  # start, landing, end, 4-pixel gaps
    assert (strip[:, :160] == frames[0][..., :3]).mean() > 0.9  # its first frame is the GIF's
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")], "a temporary file was left behind"


def test_drop_biped_refuses_a_bad_gif_name(tmp_path):
    err = run("drop_biped.py", "--quick", "--gif", tmp_path / "drop.mp4", expect_failure=True)
    assert len(err.strip().splitlines()) == 1 and "drop.mp4" in err and ".gif" in err, err


# ----- (2) a PD drive's step response ----------------------------------------------------------------
def test_pd_step_response_table_and_figure(tmp_path):
    png = tmp_path / "pd.png"
    out = run("pd_step_response.py", "--quick", "--out", png)
    (inertia,) = numbers(rf"I = {NUMBER} kg m²", out)
    assert 0.4 < inertia < 0.6  # shin 3.5 kg and foot 1.2 kg below a 0.42 m shin, plus armature
    rows = [[float(x.rstrip("%")) for x in line.split()] for line in out.splitlines()
            if re.match(r"\s*\d+\s+\d+\.\d\s", line)]
    assert len(rows) == 5, out  # ζ 0.1, 0.3, 0.7, 1 and the biped's own knee
    kp, kd, zeta, omega, plain, with_dt_kp, measured, rise, settle, final = map(list, zip(*rows))
    assert zeta[:4] == [0.1, 0.3, 0.7, 1.0] and zeta[4] > 2.0  # the knee in the air is overdamped
    assert measured == sorted(measured, reverse=True) and measured[0] > 30 and measured[3:] == [0.0, 0.0]
    assert all(m < p for m, p in zip(measured[:3], plain[:3]))  # stable PD damps more than kd alone
    assert abs(measured[0] - with_dt_kp[0]) < 5.0  # ... by about dt kp
    assert rise == sorted(rise) and all(abs(a - 0.5) < 0.01 for a in final[1:4])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and 10_000 < png.stat().st_size < 150_000


def test_pd_step_response_rejects_bad_gains(tmp_path):
    err = run("pd_step_response.py", "--zeta", "-1", "--out", tmp_path / "x.png", expect_failure=True)
    assert err.strip() == "error: --zeta -1 (valid: > 0)", err


# ----- (3) training the stand skill ------------------------------------------------------------------
def test_train_stand_quickly_trains_evaluates_and_keeps_the_run(tmp_path):
    out = run("train_stand_quickly.py", "--quick", "--results-dir", tmp_path)
    updates = re.findall(rf"update\s+(\d+)\s+steps\s+(\d+)/2048 .* return\s+{NUMBER}", out)
    assert [(u, s) for u, s, _ in updates] == [("1", "1024"), ("2", "2048")], out
    assert "trained 2048 env steps in 2 updates" in out
    episodes, mean_return, length, falls = numbers(
        rf"unassisted: {NUMBER} episodes, mean return {NUMBER}, mean length {NUMBER} s of 3 s, {NUMBER} falls", out)
    assert episodes == 4 and 0.0 < length <= 3.0 and 0 <= falls <= 4 and mean_return > 0  # stand's terms are >= 0
    run_dir = tmp_path / "stand-quick"
    assert (run_dir / "checkpoints" / "latest.pt").stat().st_size > 10_000
    with open(run_dir / "metrics.csv") as handle:
        assert [row["env_steps"] for row in csv.DictReader(handle)] == ["1024", "2048"]
    err = run("train_stand_quickly.py", "--quick", "--results-dir", tmp_path, expect_failure=True)
    assert len(err.strip().splitlines()) == 1 and "--force" in err, err  # the run is kept, not overwritten


# ----- (4) the shipped policy walking and being pushed -----------------------------------------------
def test_walk_with_the_shipped_policy_walks_forward():
    out = run("walk_with_the_shipped_policy.py", "--quick")
    forward, side, speed = numbers(rf"still walking at t 5\.0 s: {NUMBER} m forward, {NUMBER} m to the side, "
                                   rf"{NUMBER} m/s", out)
    assert 2.0 < forward < 7.0 and abs(side) < forward and 0.4 < speed < 1.4


def test_how_still_is_the_stand_measures_the_shipped_stand():
    out = run("how_still_is_the_stand.py", "--quick")
    assert "2 agents, seconds 2-4, fell: 0" in out
    rows = re.findall(rf"agent \d: pelvis {NUMBER} m high, speed {NUMBER} m/s, crept {NUMBER} m, {NUMBER} lift-offs "
                      "a second", out)
    assert len(rows) == 2
    for height, speed, creep, lift_offs in (map(float, row) for row in rows):
        assert 0.7 < height < 1.0 and 0.0 <= speed < 0.6 and 0.0 <= creep < 1.5 and 0.0 <= lift_offs < 30.0


def test_push_the_walker_control_stays_up_a_hard_push_topples():
    out = run("push_the_walker.py", "--quick")
    fell_control, side_control = numbers(rf"push\s+0 N .*fell {NUMBER} of 2; median peak sideways speed {NUMBER}", out)
    fell_pushed, _, side_pushed = numbers(
        rf"push\s+1200 N \(240\.0 N s\): fell {NUMBER} of 2, {NUMBER} s after .*sideways speed {NUMBER}", out)
    assert fell_control == 0 and fell_pushed == 2, out
    assert side_pushed > side_control + 1.0  # 240 N s on 60 kg: about 4 m/s
    assert "largest force that toppled none 0 N; smallest that toppled any 1200 N" in out


# ----- the Balance Assistant, and (5) a custom skill --------------------------------------------------
def test_assisted_and_alone():
    out = run("assisted_and_alone.py", "--quick")
    for label in ("helped at scale 0.6", "alone"):
        (up,) = numbers(rf"{label}: up\s+{NUMBER} s", out)
        assert 0.0 < up <= 1.05, out


def test_does_the_help_hold_it_up():
    def table(*overrides):
        out = run("does_the_help_hold_it_up.py", "--quick", *overrides)
        (max_torque,) = numbers(rf"max_torque {NUMBER}", out)
        rows = {line.split()[0]: [float(x) for x in line.split()[1:]] for line in out.splitlines()
                if re.match(r"0\.(00|37)\s", line)}
        assert set(rows) == {"0.00", "0.37"}, out
        for sigma, (falls, time_to_fall, speed, torque, force) in rows.items():
            assert 0 <= falls <= 8 and -0.5 < speed < 1.5 and 0 <= torque <= max_torque and force >= 0, (sigma, out)
            assert falls == 0 or 0 < time_to_fall <= 2.0
        return rows, out

    rows, out = table()
    assert rows["0.00"][0] > 0 and rows["0.00"][3] == 0, out  # walk.toml: no torque, the push topples a still biped
    rows, out = table("--set", "curriculum.balance_stiffness=2000", "--set", "curriculum.balance_damping=200")
    assert rows["0.00"][0] == 0 and rows["0.37"][0] == 0, out  # a balancing torque holds it up


def test_walk_backwards_is_one_more_skill():
    out = run("walk_backwards.py", "--quick")
    assert "-0.5 m/s -> skill 'walk_backwards'" in out and "trains 3 policies" in out, out
    returns = {skill: numbers(rf"\({skill}, target [-+]\d\.\d m/s\) standing still for 0\.5 s: return {NUMBER}", out)[0]
               for skill in ("stand", "walk", "walk_backwards")}
    # Standing still is what stand asks; a target of -0.5 m/s is missed by less than one of +1.0 m/s.
    assert returns["stand"] > returns["walk_backwards"] > returns["walk"], returns


# ----- the closing chapter: train your own walker (docs/walker.md) ----------------------------------------
SOLUTIONS = pathlib.Path(__file__).resolve().parent / "solutions"
TRAINED = ("5.1", "5.2", "6.1")  # the pieces the toy run trains with (7.1 needs the biped's curriculum)


def walker_pieces(out):
    """{exercise: its status in the table of pieces} (yours, yours (!), not done yet, broken)."""
    return dict(re.findall(r"^  (\d\.\d) .{19} (yours \(!\)|yours|not done yet|broken) ", out, re.M))


def test_train_your_own_walker_trains_with_the_solutions(tmp_path):
    out = run("train_your_own_walker.py", "--path", SOLUTIONS, "--quick", "--results-dir", tmp_path)
    assert walker_pieces(out) == {e: "yours" for e in ("5.1", "5.2", "6.1", "7.1", "4.1", "2.5", "2.4")}, out
    assert "7 of 7 pieces are yours" in out and "DIFFERS" not in out
    assert "graded only (edubiped grade), not used by training: 1.1, 1.2, 2.1, 2.2, 2.3, 2.6, 3.1" in out
    # really used: 2 updates call the GAE and the explained variance once each, 2 x 8 epochs
    # (walk.toml's) x 4 minibatches call each loss 64 times; and the run is the package's to float32 rounding
    assert "5.1 compute_gae: yours, called: compute_gae 2 times" in out, out
    assert "5.2 clipped losses: yours, called: clipped_surrogate_loss 64 times, clipped_value_loss 64 times" in out
    assert "6.1 explained_variance: yours, called: explained_variance 2 times" in out
    assert "7.1 milestone rule: none in this run (no curriculum)" in out
    (difference,) = numbers(rf"largest weight difference {NUMBER}(?:e[-+]\d+)? \(the same run\)", out)
    assert difference <= 1e-4, out
    episodes, mean_return, length, falls = numbers(
        rf"evaluation, alone: {NUMBER} episodes, mean return {NUMBER}, mean length {NUMBER} steps, {NUMBER} falls", out)
    assert episodes == 4 and mean_return > 0 and 0 < length <= 100 and falls == 0  # the toy's rewards are positive
    for run_id in ("walker", "walker-package"):
        with open(tmp_path / run_id / "metrics.csv") as handle:
            assert [row["env_steps"] for row in csv.DictReader(handle)] == ["512", "1024"]
        assert (tmp_path / run_id / "checkpoints" / "latest.pt").stat().st_size > 10_000


def test_train_your_own_walker_falls_back_on_the_untouched_exercises(tmp_path):
    out = run("train_your_own_walker.py", "--quick", "--results-dir", tmp_path)  # --path docs/examples
    assert walker_pieces(out) == {e: "not done yet" for e in ("5.1", "5.2", "6.1", "7.1", "4.1", "2.5", "2.4")}, out
    assert "0 of 7 pieces are yours" in out and "NotImplementedError: Exercise 5.1: write compute_gae" in out
    assert out.count("-> the package's own trains") == 3, out  # 5.1, 5.2, 6.1; 7.1 is not in a toy run
    for exercise in TRAINED:
        assert re.search(rf"^  {exercise} [\w ]+: the package's \(not done\)$", out, re.M), out
    assert "with the package's pieces only:" in out
    assert "largest weight difference 0.00e+00 (nothing of yours trained: the same run)" in out


def test_train_your_own_walker_trains_a_wrong_piece_and_skips_a_broken_one(tmp_path):
    answers = tmp_path / "answers"
    answers.mkdir()
    gae = (SOLUTIONS / "ex5_1_gae.py").read_text(encoding="utf-8")
    (answers / "ex5_1_gae.py").write_text(gae + """

_right = compute_gae


def compute_gae(rewards, values, next_values, terminated, segment_ends, gamma, lambd):
    return _right(rewards, values, next_values, terminated, segment_ends, gamma, 0.0)  # forgets λ
""", encoding="utf-8")
    (answers / "ex6_1_explained_variance.py").write_text("def explained_variance(v, r)\n    return 1\n")
    out = run("train_your_own_walker.py", "--path", answers, "--quick", "--results-dir", tmp_path)
    pieces = walker_pieces(out)
    assert pieces["5.1"] == "yours (!)" and pieces["6.1"] == "broken" and pieces["5.2"] == "not done yet", out
    assert "DIFFERS from the package's by up to" in out and "`edubiped grade 5.1` says where" in out
    assert "could not import ex6_1_explained_variance.py: SyntaxError at line 1" in out
    assert "no file ex5_2_ppo_loss.py" in out
    assert "5.1 compute_gae: yours, called: compute_gae 2 times" in out
    assert "6.1 explained_variance: the package's (broken)" in out
    (difference,) = numbers(rf"largest weight difference {NUMBER}(?:e[-+]\d+)? \(different runs\)", out)
    assert difference > 1e-4, out  # the wrong GAE trained: another run than the package's


def test_train_your_own_walker_runs_the_biped_curriculum_with_your_milestone_rule(tmp_path):
    """The one piece that needs the biped: 2 updates of 1024 steps, 4 agents, episodes of 50 decisions (~10 s)."""
    out = run("train_your_own_walker.py", "--path", SOLUTIONS, "--steps", 2048, "--set", "env.num_agents=4",
              "--set", "ppo.buffer_size=1024", "--set", "ppo.batch_size=512", "--set", "env.episode_steps=50",
              "--set", "ppo.num_layers=2", "--set", "ppo.hidden_units=32", "--results-dir", tmp_path)
    assert "on the biped env (skill walk) with your compute_gae, your clipped losses, your explained_variance, " \
           "your milestone rule:" in out, out
    assert len(re.findall(r"^update\s+\d+ .* lesson 0\.0 assist 1\.00 ", out, re.M)) == 2, out
    scale_calls, episodes_ended = numbers(
        rf"7\.1 milestone rule: yours, called: assistance_scale {NUMBER} times, episode_ended {NUMBER} times", out)
    assert episodes_ended >= 4 and scale_calls >= episodes_ended, out  # each agent's episodes end through it
    assert "clipped_value_loss 0 times" in out and "--set ppo.clip_value_loss=true" in out  # the configs' default
    assert f"edubiped play {tmp_path / 'walker'} --headless --record walker.mp4" in out


def test_train_your_own_walker_refuses_a_missing_folder(tmp_path):
    err = run("train_your_own_walker.py", "--path", tmp_path / "nowhere", "--quick", expect_failure=True)
    assert len(err.strip().splitlines()) == 1 and "is not a folder" in err, err
