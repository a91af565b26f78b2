"""The shell tools that carry runs across GPU machines: tools/gpu_long_run.sh's `join` of checkpoint parts.

A checkpoint comes back from a device call as 15 MB parts and a checksum; `join` must rebuild it byte for byte,
and refuse (exit 3) when a part is damaged, so that a resume never starts from a wrong file.
"""

from __future__ import annotations

import hashlib
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

TOOL = Path(__file__).resolve().parents[1] / "tools" / "gpu_long_run.sh"

pytestmark = pytest.mark.skipif(shutil.which("bash") is None or shutil.which("split") is None,
                                reason="needs bash and coreutils")


def _parts(folder: Path, name: str, data: bytes, part_bytes: int) -> None:
    """Split ``data`` into NAME.pt.aa, .ab, ... with ``split -b``, as the tool does."""
    folder.mkdir(parents=True, exist_ok=True)
    whole = folder / f"{name}.whole"
    whole.write_bytes(data)
    subprocess.run(["split", "-b", str(part_bytes), str(whole), str(folder / f"{name}.pt.")], check=True)
    whole.unlink()


def _join(folder: Path, name: str, dest: Path) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(TOOL), "join", str(folder), name, str(dest)], capture_output=True, text=True)


def test_join_rebuilds_each_run_from_one_checksum_file_and_refuses_a_damaged_part(tmp_path):
    runs = {"sasd_long": bytes(range(256)) * 41, "sasd_long_ne0": bytes(reversed(range(256))) * 37}
    parts = tmp_path / "parts"
    lines = []
    for name, data in runs.items():
        _parts(parts, name, data, part_bytes=4000)
        lines.append(f"{hashlib.sha256(data).hexdigest()}  {name}.pt")
    (parts / "checksums.sha256").write_text("\n".join(lines) + "\n")
    assert len(list(parts.glob("sasd_long.pt.??"))) == 3  # several parts, the prefix of the other run excluded

    for name, data in runs.items():
        done = _join(parts, name, tmp_path / f"{name}.pt")
        assert done.returncode == 0, done.stderr
        assert (tmp_path / f"{name}.pt").read_bytes() == data

    damaged = bytearray((parts / "sasd_long_ne0.pt.ab").read_bytes())
    damaged[10] ^= 0xFF
    (parts / "sasd_long_ne0.pt.ab").write_bytes(bytes(damaged))
    refused = _join(parts, "sasd_long_ne0", tmp_path / "again.pt")
    assert refused.returncode == 3
    assert "checksum differs" in refused.stderr


def test_join_reads_the_former_per_run_checksum_and_names_missing_parts(tmp_path):
    data = b"checkpoint bytes " * 500
    _parts(tmp_path / "old", "run", data, part_bytes=3000)
    (tmp_path / "old" / "run.pt.sha256").write_text(f"{hashlib.sha256(data).hexdigest()}  -\n")
    assert _join(tmp_path / "old", "run", tmp_path / "run.pt").returncode == 0
    assert (tmp_path / "run.pt").read_bytes() == data

    (tmp_path / "old" / "run.pt.sha256").write_text(f"{hashlib.sha256(b'other').hexdigest()}  -\n")
    assert _join(tmp_path / "old", "run", tmp_path / "run2.pt").returncode == 3

    missing = _join(tmp_path / "empty", "run", tmp_path / "x.pt")
    assert missing.returncode == 2
    assert "no parts" in missing.stderr


def _fig7_collect(tmp_path: Path, sizes: dict[str, int], env_extra: dict[str, str], events_mb: int = 0):
    """Run tools/gpu_fig7.sh's collect (phase `more`, nothing running) on fake runs; returns (stdout, archived names)."""
    work, out = tmp_path / "work", tmp_path / "out"
    for name, mb in sizes.items():
        ck = work / "runs" / name / "checkpoints" / "latest.pt"
        ck.parent.mkdir(parents=True)
        ck.write_bytes(bytes([len(name)]) * (mb * 1024 * 1024))
    if events_mb:  # incompressible, so runs.tgz takes that much of the call's transfer
        (work / "runs" / next(iter(sizes)) / "events.bin").write_bytes(np.random.default_rng(0).bytes(events_mb << 20))
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "FIG7_WORK": str(work), **env_extra}
    done = subprocess.run(["bash", str(TOOL.parent / "gpu_fig7.sh"), "more", str(out), "20"], capture_output=True,
                          text=True, env=env)
    assert done.returncode == 0, done.stderr
    parts = sorted(out.glob("hrl_ckpts.tgz*"))
    assert parts and all(p.stat().st_size <= 15 * 1024 * 1024 for p in parts)
    assert len(list(out.iterdir())) <= 8  # the device sends back at most 8 files a call
    archive = tmp_path / "joined.tgz"
    archive.write_bytes(b"".join(p.read_bytes() for p in parts))
    listed = subprocess.run(["tar", "tzf", str(archive)], capture_output=True, text=True, check=True).stdout.split()
    return done.stdout, sorted(listed)


def test_fig7_collect_sends_the_smallest_checkpoints_that_fit_and_names_the_rest(tmp_path):
    """The runs' checkpoints go back smallest first up to FIG7_CKPT_MB, split into 15 MB parts; one over the cap is
    left out by name (a part the device drops spoils the archive)."""
    sizes = {"hrl_a": 3, "hrl_b": 4, "saferl_c": 20, "saferl_d": 21}  # MB
    stdout, listed = _fig7_collect(tmp_path, sizes, {"FIG7_CKPT_MB": "30"})
    assert "checkpoints not sent (over 30 MiB" in stdout and stdout.rstrip().count("saferl_d.pt") == 1
    assert listed == ["hrl_a.pt", "hrl_b.pt", "saferl_c.pt"]


def test_fig7_collect_leaves_room_for_the_other_files_of_the_call(tmp_path):
    """With 20 MB of run events in runs.tgz, 43 MB of checkpoints no longer fit the default 44 MB: the cap is what
    the call's other files leave of 60 MB."""
    stdout, listed = _fig7_collect(tmp_path, {"hrl_a": 3, "hrl_b": 4, "saferl_c": 20, "saferl_d": 16}, {},
                                   events_mb=20)
    assert "checkpoints not sent" in stdout and "saferl_c.pt" in stdout
    assert listed == ["hrl_a.pt", "hrl_b.pt", "saferl_d.pt"]


def test_fig7_call_seconds_past_the_device_limit_are_cut_so_the_call_still_collects(tmp_path):
    """A CALL_SECONDS at the device's 600 s limit would be killed before collecting (nothing comes back): the tool
    cuts it to leave 15 s and says so; a value that is not a number of seconds is refused."""
    work, out = tmp_path / "work", tmp_path / "out"
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "FIG7_WORK": str(work), "FIG7_CALL_LIMIT": "20"}
    done = subprocess.run(["bash", str(TOOL.parent / "gpu_fig7.sh"), "more", str(out), "630"], capture_output=True,
                          text=True, env=env, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "CALL_SECONDS 630" in done.stderr and "using 5" in done.stderr
    assert "CALL_SECONDS 630" in (out / "session.log").read_text()
    bad = subprocess.run(["bash", str(TOOL.parent / "gpu_fig7.sh"), "more", str(out), "ten"], capture_output=True,
                         text=True, env=env, timeout=60)
    assert bad.returncode == 2 and "whole number of seconds" in bad.stderr


def test_fig7_skills_over_15_mib_come_back_without_their_safety_critics(tmp_path):
    """Three slim repertoires with their safety critics (8 MB each) made a skills.tgz the device dropped
    (2026-12-24): over 15 MiB, collect sends the policies and phi alone (`--keep policy`) and says so."""
    import sys

    import torch

    from safe_skills.runners.checkpoints import load_checkpoint

    committed = Path(__file__).resolve().parents[1] / "results" / "checkpoints" / "h200-2026-12-24-composition"
    base = load_checkpoint(committed / "sasd_h5_seed0_it300.pt")
    work, out = tmp_path / "work", tmp_path / "out"
    (work / "skills").mkdir(parents=True)
    generator = torch.Generator().manual_seed(0)
    for name in ("sasd_a", "sasd_b", "sasd_c"):  # incompressible stand-ins for the critics' 6.5 MB
        critic = {"weight": torch.randn(1_400_000, generator=generator)}
        torch.save({**base, "safety_critic_state_dict": critic}, work / "skills" / f"{name}.pt")
        (work / "skills" / f"{name}.log").write_text(f"{name[-1]} training log\n")
    env = {"PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin", "HOME": str(tmp_path), "FIG7_WORK": str(work)}
    done = subprocess.run(["bash", str(TOOL.parent / "gpu_fig7.sh"), "more", str(out), "30"], capture_output=True,
                          text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "exceed 15 MiB: sent without them" in done.stdout, done.stdout
    assert (out / "skills.tgz").stat().st_size <= 15 * 1024 * 1024
    unpacked = tmp_path / "unpacked"
    unpacked.mkdir()
    subprocess.run(["tar", "xzf", str(out / "skills.tgz"), "-C", str(unpacked)], check=True)
    for name in ("sasd_a", "sasd_b", "sasd_c"):
        slim = load_checkpoint(unpacked / f"{name}.pt")
        assert "safety_critic_state_dict" not in slim
        assert all(torch.equal(slim["actor_state_dict"][k], v) for k, v in base["actor_state_dict"].items())
    assert (unpacked / "sasd_a.log").read_text() == "a training log\n"  # the runs' other files come back as before


def test_fig7_hrl_starts_no_run_on_skills_still_training_here(tmp_path):
    """A run of the plan on a repertoire this machine is still training would compose half-trained skills: the
    hrl phase leaves it for a later call, by name, and starts the others (here one on committed skills, which
    then fails at once on this machine without CUDA: what matters is that it was launched)."""
    work, out = tmp_path / "work", tmp_path / "out"
    (work / "skills").mkdir(parents=True)
    (work / "warmed").write_text("")  # no warm-up rollout
    training = subprocess.Popen(["sleep", "60"])
    try:
        (work / "skills" / "sasd_new.pid").write_text(f"{training.pid}\n")
        plan = tmp_path / "plan.txt"
        plan.write_text("# NAME TASK METHOD SEED ENV_STEPS\n"
                        "ori_new_s0   orientation sasd_new 0 1000\n"
                        "ori_given_s0 orientation sasd_old 0 1000\n")
        committed = Path(__file__).resolve().parents[1] / "results" / "checkpoints" / "h100-2026-12-21"
        env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "FIG7_WORK": str(work),
               "SKILLS_SASD_OLD": str(committed / "sasd_eps005_seed0_it300.pt")}
        done = subprocess.run(["bash", str(TOOL.parent / "gpu_fig7.sh"), "hrl", str(out), "20", str(plan)],
                              capture_output=True, text=True, env=env, timeout=120)
    finally:
        training.kill()
    assert done.returncode == 0, done.stderr
    assert "ori_new_s0: its skills (sasd_new) are still training here: not started" in done.stdout, done.stdout
    assert "ori_given_s0 started" in done.stdout and "ori_new_s0 started" not in done.stdout
    assert "1 runs started" in done.stdout


def _saving_run(run_dir: Path) -> subprocess.Popen:
    """A stand-in for a detached run: on SIGINT it writes checkpoints/latest.pt and exits, as training does.

    Starts with SIGINT's default disposition and returns once its trap is set (it writes ``run_dir/trap_set``
    then): in a clean clone's full suite (2-core CPU, 2026-12-24) the stand-in twice ignored the SIGINT of this test, which
    passes alone and in this file's own run under two workers."""
    run_dir.mkdir(parents=True, exist_ok=True)
    ready = run_dir / "trap_set"
    script = (f'trap \'mkdir -p "{run_dir}/checkpoints"; echo saved > "{run_dir}/checkpoints/latest.pt"; exit 130\' INT;'
              f' : > "{ready}"; while :; do sleep 0.1; done')
    def default_sigint() -> None:  # a SIGINT ignored or blocked in this test process would be inherited by bash,
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # which cannot trap a signal ignored at its start
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})

    process = subprocess.Popen(["bash", "-c", script], preexec_fn=default_sigint)
    deadline = time.monotonic() + 30
    while not ready.exists():
        assert process.poll() is None and time.monotonic() < deadline, "the stand-in run did not start"
        time.sleep(0.05)
    return process


def test_fig7_stop_saves_the_named_runs_and_brings_back_their_checkpoints(tmp_path):
    """`stop OUT S NAME` sends one SIGINT to NAME's run alone (the others go on), waits for its checkpoint and
    collects it; an unknown name is said, not ignored; the collection reports its own duration."""
    work, out = tmp_path / "work", tmp_path / "out"
    runs = work / "runs"
    runs.mkdir(parents=True)
    stopped, kept = _saving_run(runs / "hrl_a"), _saving_run(runs / "hrl_b")
    try:
        (runs / "hrl_a.pid").write_text(f"{stopped.pid}\n")
        (runs / "hrl_b.pid").write_text(f"{kept.pid}\n")
        env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "FIG7_WORK": str(work), "FIG7_COLLECT_SECONDS": "5"}
        done = subprocess.run(["bash", str(TOOL.parent / "gpu_fig7.sh"), "stop", str(out), "30", "hrl_a", "nosuch"],
                              capture_output=True, text=True, env=env, timeout=60)
        assert done.returncode == 0, done.stderr
        assert stopped.wait(timeout=5) == 130
        assert kept.poll() is None  # not named: still running
    finally:
        stopped.kill()
        kept.kill()
    assert "SIGINT to hrl_a" in done.stdout and "SIGINT to hrl_b" not in done.stdout
    assert "stop: no run nosuch on this machine" in done.stdout
    assert "collected in" in done.stdout
    listed = subprocess.run(["tar", "tzf", str(out / "hrl_ckpts.tgz")], capture_output=True, text=True,
                            check=True).stdout.split()
    assert listed == ["hrl_a.pt"]


def test_fig7_runs_are_left_the_collect_margin_and_a_bad_margin_is_refused(tmp_path):
    """With a run still going, `more OUT 20` and FIG7_COLLECT_SECONDS=15 collects after about 5 s, not at 20 s
    (the collection needs that time before the call's end); a margin that is not a number of seconds is refused."""
    import time

    work, out = tmp_path / "work", tmp_path / "out"
    (work / "runs").mkdir(parents=True)
    running = subprocess.Popen(["sleep", "60"])
    try:
        (work / "runs" / "hrl_a.pid").write_text(f"{running.pid}\n")
        env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "FIG7_WORK": str(work), "FIG7_COLLECT_SECONDS": "15"}
        started = time.monotonic()
        done = subprocess.run(["bash", str(TOOL.parent / "gpu_fig7.sh"), "more", str(out), "20"], capture_output=True,
                              text=True, env=env, timeout=60)
        took = time.monotonic() - started
        assert running.poll() is None  # `more` stops nothing
    finally:
        running.kill()
    assert done.returncode == 0, done.stderr
    assert 4 <= took < 14, took
    env["FIG7_COLLECT_SECONDS"] = "a minute"
    bad = subprocess.run(["bash", str(TOOL.parent / "gpu_fig7.sh"), "more", str(out), "20"], capture_output=True,
                         text=True, env=env, timeout=60)
    assert bad.returncode == 2 and "FIG7_COLLECT_SECONDS must be a whole number" in bad.stderr


SPLIT_TOOL = Path(__file__).resolve().parents[1] / "tools" / "gpu_bundle_split.sh"
# The lines of ../shared/gpu/setup.sh that gpu_bundle_split.sh rewrites (the shared file is not in a clone).
_HALF_SETUP = """#!/usr/bin/env bash
if [ ! -f /tmp/site/.ready ]; then
  part2="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
  if [ ! -f /tmp/gpu-stash/bundle.aa ]; then
    echo "part 1 is not on this machine: first run 'bash .gpu/part1/stash.sh' with carry [\\".gpu/part1\\"]" >&2
    return 1 2>/dev/null || exit 1
  fi
  rm -rf /tmp/site && mkdir -p /tmp/site
  cat /tmp/gpu-stash/bundle.aa "$part2/bundle.ab" | xz -d | tar x -C /tmp/site && touch /tmp/site/.ready
  cp "$part2/setup.sh" /tmp/gpu-stash/setup.sh
fi
"""


@pytest.mark.skipif(shutil.which("xz") is None, reason="needs xz")
@pytest.mark.parametrize("pieces", [3, 4])
def test_bundle_split_pieces_rebuild_the_bundle_and_the_setup_reads_them_in_order(tmp_path, pieces):
    rng = np.random.default_rng(pieces)
    payload = tmp_path / "payload"
    payload.mkdir()
    (payload / "data.bin").write_bytes(rng.integers(0, 256, 200_000, dtype=np.uint8).tobytes())
    project = tmp_path / "project"
    (project / ".gpu" / "part1").mkdir(parents=True)
    (project / ".gpu" / "part2").mkdir()
    bundle = tmp_path / "site.tar.xz"
    subprocess.run(f"tar cf - -C {payload} . | xz -0 > {bundle}", shell=True, check=True)
    whole = bundle.read_bytes()
    half = (len(whole) + 1) // 2
    (project / ".gpu" / "part1" / "bundle.aa").write_bytes(whole[:half])
    (project / ".gpu" / "part2" / "bundle.ab").write_bytes(whole[half:])
    (project / ".gpu" / "part2" / "setup.sh").write_text(_HALF_SETUP)
    made = subprocess.run(["bash", str(SPLIT_TOOL), str(pieces)], cwd=project, capture_output=True, text=True)
    assert made.returncode == 0, made.stderr
    got = b"".join((project / ".gpu" / f"piece{i}" / f"piece.{i}").read_bytes() for i in range(1, pieces + 1))
    assert got == whole
    sizes = [(project / ".gpu" / f"piece{i}" / f"piece.{i}").stat().st_size for i in range(1, pieces + 1)]
    assert max(sizes) - min(sizes) <= len(whole) // pieces  # even pieces, the last one possibly shorter
    setup = (project / ".gpu" / f"piece{pieces}" / "setup.sh").read_text()
    stashed = " ".join(f"/tmp/gpu-stash/piece.{i}" for i in range(1, pieces))
    assert f'cat {stashed} "$part2/piece.{pieces}"' in setup
    assert f"/tmp/gpu-stash/piece.{pieces - 1} ]" in setup and "bundle.aa" not in setup
    for i in range(1, pieces):
        assert f"piece.{i}" in (project / ".gpu" / f"piece{i}" / "stash.sh").read_text()
    # The setup, pointed at this test's folders instead of /tmp, unpacks the payload from the pieces.
    stash, site = tmp_path / "stash", tmp_path / "site"
    stash.mkdir()
    for i in range(1, pieces):
        shutil.copy(project / ".gpu" / f"piece{i}" / f"piece.{i}", stash)
    local = setup.replace("/tmp/gpu-stash", str(stash)).replace("/tmp/site", str(site))
    (project / ".gpu" / f"piece{pieces}" / "setup.sh").write_text(local)
    run = subprocess.run(["bash", "-c", f"source .gpu/piece{pieces}/setup.sh"], cwd=project, capture_output=True,
                         text=True)
    assert run.returncode == 0, run.stderr
    assert (site / "data.bin").read_bytes() == (payload / "data.bin").read_bytes()


def test_bundle_split_refuses_a_bad_piece_count_and_a_missing_bundle(tmp_path):
    bad = subprocess.run(["bash", str(SPLIT_TOOL), "12"], cwd=tmp_path, capture_output=True, text=True)
    assert bad.returncode == 2 and "PIECES" in bad.stderr
    missing = subprocess.run(["bash", str(SPLIT_TOOL)], cwd=tmp_path, capture_output=True, text=True)
    assert missing.returncode == 2 and "pack.sh" in missing.stderr
