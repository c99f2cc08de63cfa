"""train.py end to end on tiny configurations: artefacts, reproducibility, resume, interruption, locking."""

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agents import train
from baselines.rundir import RunLock, recover_units, write_unit
from uav_payload_env.scenarios import EVAL_SEED_BASE

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MPLBACKEND": "Agg"}
# Three chunks of 256 steps (2 envs x 64 steps x 2 rollouts), a checkpoint after each, an evaluation
# after every second one and at the end (so the training returns of a chunk cross a checkpoint).
TINY = ["--smoke", "--timesteps", "768", "--eval-freq", "512", "--no-progress", "--base", "dobc", "--warm-start", "pd"]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "smoke"
    assert train.main([*TINY, "--out", str(out)]) == 0
    return out


def _parameters(run_dir: Path, name: str = "model.zip") -> dict:
    import zipfile

    import torch

    with zipfile.ZipFile(run_dir / name) as archive:
        import io

        state = torch.load(io.BytesIO(archive.read("policy.pth")), weights_only=True)
    return {k: v.numpy() for k, v in state.items()}


def _eval_rows(run_dir: Path) -> list[dict]:
    with (run_dir / "eval.csv").open() as fh:
        return list(csv.DictReader(fh))


def _assert_same_run(a: Path, b: Path) -> None:
    first, second = _parameters(a), _parameters(b)
    assert first.keys() == second.keys()
    for key in first:
        np.testing.assert_array_equal(first[key], second[key], err_msg=key)
    strip = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in _eval_rows(a)]
    assert strip == [{k: v for k, v in r.items() if k != "wall_time_s"} for r in _eval_rows(b)]


def test_smoke_run_writes_every_artefact(smoke_run):
    for name in ("model.zip", "vecnormalize.npz", "best/model.zip", "best/vecnormalize.npz", "best/meta.json",
                 "config.json", "result.json", "warm_start.json", "eval.csv", "learning_curve.png",
                 "checkpoints/state.json"):  # fmt: skip
        assert (smoke_run / name).is_file(), name
    config = json.loads((smoke_run / "config.json").read_text())
    assert config["args"]["base"] == "dobc" and config["seeds"]["evaluation"][0] == EVAL_SEED_BASE
    assert config["schedule"]["chunk_steps"] == 256 and config["schedule"]["total_timesteps"] == 768
    assert set(config["versions"]) >= {"torch", "stable_baselines3", "numpy"}
    rows = _eval_rows(smoke_run)
    assert [int(r["timesteps"]) for r in rows] == [0, 512, 768]
    assert all(np.isfinite(float(r["iae"])) for r in rows)
    assert all(r["train_return"] != "" for r in rows[1:])  # the stochastic policy's return beside it
    best = json.loads((smoke_run / "best" / "meta.json").read_text())
    assert float(best["iae"]) == min(float(r["iae"]) for r in rows)


def test_smoke_run_is_warm_started_and_records_it(smoke_run):
    config = json.loads((smoke_run / "config.json").read_text())
    assert config["algo"] == "ppo" and config["args"]["warm_start"] == "pd"
    record = json.loads((smoke_run / "warm_start.json").read_text())
    assert record["samples"] == 256 and record["mse_last_epoch"] < record["mse_first_epoch"]
    assert record["prior"] == {"kp": 1.5, "kd": 1.5} and np.isfinite(record["prior_alone"]["iae"])


def test_same_command_and_seed_give_the_same_model(smoke_run, tmp_path):
    """Reproducibility: torch single-threaded, every stream seeded; another seed gives another model."""
    again, other = tmp_path / "again", tmp_path / "other"
    assert train.main([*TINY, "--out", str(again)]) == 0
    assert train.main([*TINY, "--out", str(other), "--seed", "1"]) == 0
    _assert_same_run(smoke_run, again)
    first, third = _parameters(smoke_run), _parameters(other)
    assert any(not np.array_equal(first[k], third[k]) for k in first)


def test_sac_smoke_run(tmp_path):
    out = tmp_path / "sac"
    assert train.main(["--smoke", "--algo", "sac", "--out", str(out), "--no-progress"]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["args"]["warm_start"] == "none" and not (out / "warm_start.json").exists()
    assert (out / "model.zip").is_file()


def test_refuses_to_overwrite_a_run_and_a_complete_run_needs_nothing(smoke_run, capsys):
    with pytest.raises(SystemExit) as exc:
        train.main([*TINY, "--out", str(smoke_run)])
    assert exc.value.code == 2 and "--resume" in capsys.readouterr().err
    stamp = (smoke_run / "config.json").read_bytes()
    assert train.main(["--resume", "--out", str(smoke_run), "--no-progress"]) == 0
    assert "complete" in capsys.readouterr().out
    assert (smoke_run / "config.json").read_bytes() == stamp


def test_resume_refuses_a_contradicting_option(smoke_run, capsys):
    with pytest.raises(SystemExit) as exc:
        train.main(["--resume", "--out", str(smoke_run), "--seed", "3"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--seed 3 contradicts the run's recorded 0" in err


def _start(cmd_args, out):
    cmd = [sys.executable, str(ROOT / "train.py"), *cmd_args, "--out", str(out)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT, env=ENV)


def _wait_for(predicate, proc, timeout=240.0):
    deadline = time.time() + timeout
    while not predicate():
        assert proc.poll() is None, f"train.py ended early:\n{proc.stdout.read()[-3000:]}"
        assert time.time() < deadline, "timed out"
        time.sleep(0.05)


def _checkpoint_steps(out: Path) -> int:
    try:
        return json.loads((out / "checkpoints" / "state.json").read_text())["timesteps"]
    except (FileNotFoundError, json.JSONDecodeError):
        return -1


def _resume(out: Path, extra=()):
    cmd = [sys.executable, str(ROOT / "train.py"), "--resume", "--out", str(out), "--no-progress", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=ENV, timeout=600)


def test_sigint_stops_at_a_checkpoint_and_resume_gives_the_uninterrupted_model(smoke_run, tmp_path):
    out = tmp_path / "inter rupted"  # a space: the printed resume command must still work when pasted
    proc = _start(TINY, out)
    _wait_for(lambda: _checkpoint_steps(out) >= 256, proc)  # after the first chunk
    proc.send_signal(signal.SIGINT)
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, output[-2000:]
    assert "Traceback" not in output
    last = output.strip().splitlines()[-1]
    assert last.startswith("interrupted; checkpoint at step") and f"python train.py --resume --out '{out}'" in last
    record = (out / "config.json").read_bytes()
    result = _resume(out)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert (out / "config.json").read_bytes() == record  # resume never rewrites the record
    _assert_same_run(smoke_run, out)


@pytest.mark.slow
@pytest.mark.parametrize("moment", ["before_first_checkpoint", "after_a_checkpoint"])
def test_sigkill_then_the_same_or_resume_command_gives_the_uninterrupted_model(smoke_run, tmp_path, moment):
    out = tmp_path / moment
    proc = _start(TINY, out)
    if moment == "before_first_checkpoint":
        _wait_for(lambda: (out / "config.json").exists(), proc)
    else:
        _wait_for(lambda: _checkpoint_steps(out) >= 256, proc)
        time.sleep(float(np.random.default_rng().uniform(0.0, 1.0)))
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    if moment == "before_first_checkpoint" and _checkpoint_steps(out) < 0:
        result = subprocess.run([sys.executable, str(ROOT / "train.py"), *TINY, "--out", str(out)],
                                capture_output=True, text=True, cwd=ROOT, env=ENV, timeout=600)  # fmt: skip
        assert "starting the run from the beginning" in result.stdout
    else:
        result = _resume(out)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    _assert_same_run(smoke_run, out)


def test_a_second_writer_is_refused(tmp_path, capsys):
    out = tmp_path / "busy"
    with RunLock(out, "run directory"), pytest.raises(SystemExit) as exc:
        train.main([*TINY, "--out", str(out)])
    assert exc.value.code == 2
    assert f"run directory {out} is being written by another process (pid {os.getpid()})" in capsys.readouterr().err


def test_unit_writes_survive_a_kill_at_every_point(tmp_path):
    def files(tag):
        def write(folder):
            (folder / "model.zip").write_text(tag)
            (folder / "vecnormalize.npz").write_text(tag)

        return write

    write_unit(tmp_path / "best", files("old"))
    # Killed while writing the new unit: the old one stays, the partial one goes.
    (tmp_path / "best.new").mkdir()
    (tmp_path / "best.new" / "model.zip").write_text("new")
    recover_units(tmp_path)
    assert not (tmp_path / "best.new").exists() and (tmp_path / "best" / "model.zip").read_text() == "old"
    # Killed between the two renames: the complete new unit is promoted, the old one removed.
    write_unit(tmp_path / "best.tmpcopy", files("new"))
    os.rename(tmp_path / "best.tmpcopy", tmp_path / "best.new")
    os.rename(tmp_path / "best", tmp_path / "best.old")
    recover_units(tmp_path)
    assert {p.name for p in tmp_path.iterdir()} == {"best"}
    assert {(tmp_path / "best" / n).read_text() for n in ("model.zip", "vecnormalize.npz")} == {"new"}


def test_corrupt_checkpoint_records_give_one_line_errors(smoke_run, tmp_path, capsys):
    import shutil

    out = tmp_path / "corrupt"
    shutil.copytree(smoke_run, out)
    state = out / "checkpoints" / "state.json"
    state.write_text(state.read_text()[:40])
    with pytest.raises(SystemExit):
        train.main(["--resume", "--out", str(out)])
    assert "state.json is corrupt" in capsys.readouterr().err
    good = json.loads((smoke_run / "checkpoints" / "state.json").read_text())
    state.write_text(json.dumps({**good, "model": "ckpt_999.zip"}))
    with pytest.raises(SystemExit):
        train.main(["--resume", "--out", str(out)])
    assert "names a missing checkpoint file 'ckpt_999.zip'" in capsys.readouterr().err


@pytest.mark.parametrize(
    "args, message",
    [
        (["--timesteps", "0"], "--timesteps must be positive"),
        (["--seed", "-1"], "--seed must be in"),
        (["--env", "Nope-v0"], "is neither a registered id nor a mixture"),
        (["--env", "CartPole-v1"], "is a Gymnasium environment but not one of this project's"),
        (["--residual-scale", "2"], "--residual-scale"),
        (["--net-arch", "a,b"], "--net-arch"),
        (["--prior-kp", "nan"], "--prior-kp"),
        (["--bc-steps", "0"], "--bc-steps"),
        (["--critic-warmup", "-1"], "--critic-warmup"),
        (["--smoke", "--n-steps", "1", "--n-envs", "1"], "--n-steps x --n-envs must be at least 2"),
        (["--batch-size", "1"], "--batch-size must be at least 2"),
        (["--setpoint-scale", "100"], "--setpoint-scale must be in (0, 10]"),
        (["--residual", "accel", "--accel-scale", "50"], "--accel-scale must be in (0, 20]"),
        (["--net-arch", "30000,30000"], "--net-arch: net_arch [30000, 30000]"),
        (["--net-arch", ",".join(["8"] * 65)], "--net-arch has 65 layers, more than 64"),
        (["--n-steps", "100000000"], "samples per rollout, more than"),
        (["--resume", "--overwrite"], "--resume and --overwrite exclude each other"),
        (["--warm-start", "pd", "--algo", "sac"], "--warm-start pd needs"),
        (["--warm-start", "pd", "--base", "none"], "--warm-start pd needs"),
        (["--resume"], "does not exist (no run to resume)"),
    ],
)
def test_train_rejects_bad_arguments(tmp_path, args, message, capsys):
    with pytest.raises(SystemExit) as exc:
        train.main(["--out", str(tmp_path / "r"), *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "usage" in err and message in err


def test_out_that_is_a_file_is_an_argument_error(tmp_path, capsys):
    path = tmp_path / "file"
    path.write_text("x")
    with pytest.raises(SystemExit) as exc:
        train.main(["--out", str(path)])
    assert exc.value.code == 2 and "is not a directory" in capsys.readouterr().err


def test_help_documents_every_option():
    result = subprocess.run([sys.executable, str(ROOT / "train.py"), "--help"], capture_output=True, text=True,
                            timeout=60, env=ENV)  # fmt: skip
    assert result.returncode == 0
    text = " ".join(result.stdout.split())  # one default per option, none of them "None"
    assert (
        "(default: None)" not in text
        and "(default: False)" not in text
        and not re.search(r"\(default: [^()]*\) \(default:", text)
    )
    for action in train.build_parser()._actions:
        for flag in action.option_strings:
            assert flag in result.stdout
        assert action.help, f"{action.dest} has no help text"


def test_sigint_before_the_first_checkpoint_then_the_same_command_gives_the_uninterrupted_model(smoke_run, tmp_path):
    out = tmp_path / "early"
    proc = _start(TINY, out)
    time.sleep(1.0)  # importing torch, building the environments
    proc.send_signal(signal.SIGINT)
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in output, output[-2000:]
    assert (
        output.strip().splitlines()[-1]
        == "interrupted before the first checkpoint; rerun the same command to start again"
    )
    assert train.main([*TINY, "--out", str(out)]) == 0
    _assert_same_run(smoke_run, out)


def test_a_finished_run_without_checkpoints_is_never_deleted(tmp_path, capsys):
    import shutil

    out = tmp_path / "shipped"
    shutil.copytree(ROOT / "agents" / "pretrained" / "residual_dobc_tuned", out)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert Path("best/model.zip") in before
    with pytest.raises(SystemExit) as exc:
        train.main([*TINY, "--out", str(out)])
    assert exc.value.code == 2 and "no checkpoint to resume from" in capsys.readouterr().err
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != ".lock"} == before


def test_resume_before_the_first_checkpoint_restarts_and_keeps_the_command(smoke_run, tmp_path, capsys):
    import shutil

    out = tmp_path / "restart"
    shutil.copytree(smoke_run, out)
    for name in ("checkpoints", "model.zip", "vecnormalize.npz", "result.json"):
        path = out / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    command = json.loads((out / "config.json").read_text())["command"]
    assert train.main(["--resume", "--out", str(out), "--no-progress"]) == 0
    assert "starting the run from the beginning" in capsys.readouterr().out
    assert json.loads((out / "config.json").read_text())["command"] == command
    _assert_same_run(smoke_run, out)


@pytest.mark.parametrize(
    "target, edit, message",
    [
        ("config.json", lambda r: r["args"].update(seed="0"), "seed = '0' is not a valid value"),
        ("config.json", lambda r: r["args"].update(net_arch=64), "net_arch = 64 is not a valid value"),
        ("config.json", lambda r: r["args"].update(base="pid"), "base = 'pid' is not a valid value"),
        ("config.json", lambda r: r["hyperparameters"].update(gamma="x"), "hyperparameters"),
        ("config.json", lambda r: [], "is not a train.py run record"),
        ("checkpoints/state.json", lambda r: r.update(best_iae="abc"), "best_iae = 'abc'"),
        ("checkpoints/state.json", lambda r: r.update(chunk="x"), "chunk = 'x'"),
        ("checkpoints/state.json", lambda r: r.update(rows=5), "rows = 5"),
        ("checkpoints/state.json", lambda r: r.update(model="../x.zip"), "model = '../x.zip'"),
    ],
)
def test_edited_run_records_give_one_line_errors(smoke_run, tmp_path, capsys, target, edit, message):
    import shutil

    out = tmp_path / "edited"
    shutil.copytree(smoke_run, out)
    record = json.loads((out / target).read_text())
    changed = edit(record)
    (out / target).write_text(json.dumps(record if changed is None else changed))
    with pytest.raises(SystemExit) as exc:
        train.main(["--resume", "--out", str(out)])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("name", ["ckpt_768.zip", "ckpt_768_vecnormalize.npz"])
def test_truncated_checkpoint_files_give_one_line_errors(smoke_run, tmp_path, capsys, name):
    import shutil

    out = tmp_path / "truncated"
    shutil.copytree(smoke_run, out)
    (out / "result.json").unlink()  # not complete: the resume has to load the checkpoint
    path = out / "checkpoints" / name
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(SystemExit) as exc:
        train.main(["--resume", "--out", str(out), "--timesteps", "768"])
    assert exc.value.code == 2
    assert "the checkpoint cannot be loaded" in capsys.readouterr().err


def test_a_symlinked_lock_file_is_refused_and_its_target_kept(tmp_path, capsys):
    victim = tmp_path / "victim"
    victim.write_text("important data")
    out = tmp_path / "linked"
    out.mkdir()
    (out / ".lock").symlink_to(victim)
    with pytest.raises(SystemExit):
        train.main([*TINY, "--out", str(out)])
    assert "symbolic link" in capsys.readouterr().err and victim.read_text() == "important data"


@pytest.mark.parametrize(
    "names", [("eval.csv", "learning_curve.png"), ("warm_start.json",), ("best/notes.txt",), ("checkpoints/a",)]
)
def test_files_a_run_would_replace_in_a_directory_that_is_not_a_run_are_kept(tmp_path, names, capsys):
    out = tmp_path / "mine"
    for name in names:
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text(f"the user's {name}")
    with pytest.raises(SystemExit) as exc:
        train.main([*TINY, "--out", str(out)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "is not a train.py run directory" in err and names[0].split("/")[0] in err
    for name in names:
        assert (out / name).read_text() == f"the user's {name}"
    assert not (out / "config.json").exists()


def test_an_empty_out_is_an_argument_error_not_the_current_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        train.main([*TINY, "--out", ""])
    assert exc.value.code == 2 and "--out: must be a directory path" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_bad_options_create_nothing(tmp_path):
    out = tmp_path / "never"
    with pytest.raises(SystemExit):
        train.main(["--env", "CartPole-v1", "--out", str(out)])
    assert not out.exists()


def test_an_option_equal_to_the_recorded_default_is_not_a_contradiction(smoke_run, capsys):
    # --n-envs was left to the smoke configuration (2); saying it explicitly agrees with the record.
    assert train.main(["--resume", "--out", str(smoke_run), "--n-envs", "2", "--no-progress"]) == 0
    assert "nothing to do" in capsys.readouterr().out


def test_train_bases_are_the_realizable_baselines():
    from baselines.policy import BASES

    assert set(train.BASES) == (set(BASES) - {"dobc-oracle"}) | {"none"}


@pytest.mark.parametrize("target", ["config.json", "checkpoints/state.json"])
@pytest.mark.parametrize("kind", ["deep", "device"])
def test_run_records_that_cannot_be_read_are_one_line_errors(smoke_run, tmp_path, capsys, target, kind):
    import shutil

    out = tmp_path / "run"
    shutil.copytree(smoke_run, out)
    path = out / target
    path.unlink()
    if kind == "deep":
        path.write_bytes(b"[" * 100_000 + b"]" * 100_000)
    else:
        path.symlink_to("/dev/zero")  # a read that never ends
    with pytest.raises(SystemExit) as exc:
        train.main(["--resume", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    message = "nested too deeply" if kind == "deep" else "is not a regular file"
    assert exc.value.code == 2 and str(path) in err and message in err and "Traceback" not in err


def test_resuming_with_another_thread_count_says_it_breaks_bit_equality(smoke_run, tmp_path, capsys):
    import shutil

    out = tmp_path / "run"
    shutil.copytree(smoke_run, out)
    assert json.loads((out / "config.json").read_text())["torch_threads"] == 1
    capsys.readouterr()
    assert train.main(["--resume", "--out", str(out), "--threads", "2", "--no-progress"]) == 0
    assert "note: --threads 2 differs from the run's 1" in capsys.readouterr().out
    assert train.main(["--resume", "--out", str(out), "--no-progress"]) == 0
    assert "note:" not in capsys.readouterr().out


def test_overwrite_removes_a_symlinked_run_entry_and_keeps_its_target(smoke_run, tmp_path):
    import shutil

    out = tmp_path / "run"
    shutil.copytree(smoke_run, out)
    elsewhere = tmp_path / "elsewhere"
    shutil.move(out / "checkpoints", elsewhere)
    (out / "checkpoints").symlink_to(elsewhere, target_is_directory=True)
    before = sorted(p.name for p in elsewhere.iterdir())
    assert train.main([*TINY, "--out", str(out), "--overwrite"]) == 0
    assert sorted(p.name for p in elsewhere.iterdir()) == before  # the link's target is untouched
    assert (out / "checkpoints").is_dir() and not (out / "checkpoints").is_symlink()


@pytest.mark.parametrize("option", ["--timesteps", "--max-episode-steps"])
def test_smoke_refuses_an_explicit_zero_instead_of_replacing_it(tmp_path, option, capsys):
    from agents import train as train_module

    with pytest.raises(SystemExit) as exit_info:
        train_module.main(["--smoke", option, "0", "--out", str(tmp_path / "run")])
    assert exit_info.value.code == 2 and f"{option} must be positive, got 0" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "options, message",
    [
        (["--residual", "setpoint", "--residual-scale", "0.5"], "--residual-scale acts only with --residual torque"),
        (
            ["--base", "none", "--residual-scale", "0.5"],
            "--residual-scale acts only with --residual torque and a --base",
        ),
        (["--residual", "torque", "--setpoint-scale", "0.2"], "--setpoint-scale acts only with --residual setpoint"),
        (["--accel-scale", "2"], "--accel-scale acts only with --residual accel"),
        (["--prior-kp", "1.0"], "--prior-kp acts only with --warm-start pd"),
        (["--bc-steps", "1000"], "--bc-steps acts only with --warm-start pd"),
    ],
)
def test_an_option_the_run_would_not_use_is_refused(tmp_path, options, message, capsys):
    # Found by a black-box review (2026-12-19): recorded in config.json and silently without effect.
    from agents import train as train_module

    with pytest.raises(SystemExit):
        train_module.main(["--smoke", *options, "--out", str(tmp_path / "run")])
    assert message in capsys.readouterr().err and not (tmp_path / "run").exists()


def test_resume_of_a_missing_directory_and_a_dangling_out_link_are_named(tmp_path, capsys):
    from agents import train as train_module

    with pytest.raises(SystemExit):
        train_module.main(["--resume", "--out", str(tmp_path / "missing")])
    assert "does not exist (no run to resume)" in capsys.readouterr().err and not (tmp_path / "missing").exists()
    (tmp_path / "link").symlink_to(tmp_path / "gone")
    with pytest.raises(SystemExit):
        train_module.main(["--smoke", "--out", str(tmp_path / "link")])
    assert "is a symbolic link to" in capsys.readouterr().err  # was "[Errno 17] File exists"
