"""The GPU half's shell scripts, run here with a stand-in ``python3`` on PATH that plays
the training and export stages: what comes back for a family that finished and for one
that failed (experiments/weak_device.sh)."""

import os
import stat
import subprocess
import tarfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# train: factor_vae diverges (exit 1, the error line dvae_jax's errors print), the others
# finish; export: writes the parameters file into --out; anything else (the card's
# version line) succeeds silently.
FAKE_PYTHON = """#!/usr/bin/env bash
case "$*" in
  *--stage=train*configs/factor_vae.py*)
    echo "step 5 | 1e5 samples/s"; echo "error: training diverged at step 5"; exit 1;;
  *--stage=train*) echo "step 9 | 2e5 samples/s"; exit 0;;
  *--stage=export*)
    for a in "$@"; do case $a in --out=*) echo x > "${a#--out=}/params_beta1.npz";; esac; done
    exit 0;;
  *) exit 0;;
esac
"""


def _run_weak_device(tmp_path, families):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    fake = bin_dir / "python3"
    fake.write_text(FAKE_PYTHON)
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    out = tmp_path / "out"
    out.mkdir(exist_ok=True)
    env = {
        **os.environ,
        "PATH": f"{bin_dir}:{os.environ['PATH']}",
        "OUT": str(out),
        "ROOT": str(tmp_path / "runs"),
        "FAMILIES": families,
    }
    script = os.path.join(REPO, "experiments", "weak_device.sh")
    subprocess.run(["bash", script], cwd=REPO, env=env, check=True, capture_output=True)
    return out


def test_weak_device_exports_a_failed_family_apart(tmp_path):
    out = _run_weak_device(tmp_path, "ada_gvae_k1 factor_vae")
    assert sorted(os.listdir(out)) == ["ada_gvae_k1.tar.gz", "card.txt", "factor_vae.failed.tar.gz"]
    for name in ("ada_gvae_k1.tar.gz", "factor_vae.failed.tar.gz"):
        with tarfile.open(out / name) as tar:
            assert "./params_beta1.npz" in tar.getnames()
    card = (out / "card.txt").read_text()
    assert "factor_vae train exit: 1" in card
    assert "error: training diverged at step 5" in card
    runs = tmp_path / "runs"
    assert (runs / "ada_gvae_k1" / "trained").exists()
    assert not (runs / "factor_vae" / "trained").exists()  # tried again by the next call

    # The next call: the finished family is skipped, the failed one trained again.
    for name in os.listdir(out):
        os.remove(out / name)
    out = _run_weak_device(tmp_path, "ada_gvae_k1 factor_vae")
    assert sorted(os.listdir(out)) == ["card.txt", "factor_vae.failed.tar.gz"]
    assert "ada_gvae_k1: trained in an earlier call" in (out / "card.txt").read_text()
