"""A push is checked before the work: ``collect``, ``record`` and ``augment`` with ``--push_to_hub=true`` stop
with one line naming the problem (offline mode, no token, a bad repo id) before anything is recorded."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from huggingface_hub import HfApi
from huggingface_hub import constants as hub_constants

from lerobot_dough.dataset.hub import HubPushError, check_hub_push

DOUGH = str(Path(sys.executable).parent / "lerobot-dough")
#: Where huggingface_hub finds a token besides HF_HOME (cleared for the "no token" case).
TOKEN_VARIABLES = ("HF_TOKEN", "HUGGING_FACE_HUB_TOKEN", "HF_TOKEN_PATH", "HF_OIDC_RESOURCE")


def _env(tmp_path: Path, case: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in TOKEN_VARIABLES}
    env.update(OMP_NUM_THREADS="1", MPLBACKEND="Agg", HF_DATASETS_OFFLINE="1")
    env["HF_LEROBOT_HOME"] = str(tmp_path / "lerobot_home")
    empty_home = tmp_path / "hf_home"
    empty_home.mkdir(exist_ok=True)
    env["HF_HOME"] = str(empty_home)  # no saved login in it
    if case == "offline":
        env.update(HF_HUB_OFFLINE="1", HF_TOKEN="hf_not_used")
    elif case == "no_token":
        env["HF_HUB_OFFLINE"] = "0"  # online, so that the token is what is missing
    else:  # a bad repo id: offline too, so that nothing could reach the network even if the order changed
        env["HF_HUB_OFFLINE"] = "1"
    return env


def _run_refused(args: list[str], cwd: Path, case: str) -> str:
    """Run ``lerobot-dough ARGS``; it must exit 2 with one error line, which is returned."""
    work = cwd / "work"
    work.mkdir()
    proc = subprocess.run(
        [DOUGH, *args], cwd=work, env=_env(cwd, case), capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 2, (proc.stdout[-2000:], proc.stderr[-3000:])
    errors = [line for line in proc.stderr.splitlines() if ": error: " in line]
    assert len(errors) == 1 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert list(work.iterdir()) == []  # nothing recorded, no folder created
    assert not (cwd / "lerobot_home").exists()
    return errors[0]


@pytest.mark.parametrize(
    ("case", "repo_id", "message"),
    [
        ("offline", "someone/dough", "offline mode is on (HF_HUB_OFFLINE)"),
        ("no_token", "someone/dough", "no Hugging Face token (set HF_TOKEN or run 'hf auth login')"),
        ("bad_repo", "some one/dough!", "--repo_id is not a Hub repo id"),
        ("bad_repo", "dough", "--repo_id must be <user or organisation>/<name>"),
    ],
)
def test_collect_checks_the_push_before_it_plays(
    tmp_path: Path, case: str, repo_id: str, message: str
) -> None:
    args = ["collect", f"--repo_id={repo_id}", "--root=ds", "--goals=[block]", "--max_steps=2", "--workers=1"]
    line = _run_refused([*args, "--push_to_hub=true"], tmp_path, case)
    assert line.startswith("lerobot-dough collect: error: cannot push") and message in line, line


def test_record_checks_the_push_before_the_robot_moves(tmp_path: Path) -> None:
    args = [
        "record",
        "--robot.type=dough_sim",
        "--robot.fidelity=fast",
        f"--robot.calibration_dir={tmp_path / 'calibration'}",
        "--source=scripted",
        "--repo_id=someone/dough_rec",
        "--root=rec",
        "--num_episodes=1",
        "--max_steps=2",
        "--push_to_hub=true",
    ]
    line = _run_refused(args, tmp_path, "no_token")
    assert (
        "lerobot-dough record: error: cannot push 'someone/dough_rec'" in line
        and "no Hugging Face token" in line
    )
    assert not (tmp_path / "calibration").exists()


def test_augment_checks_the_push_before_it_generates(
    small_dataset: tuple[Path, list[dict]], tmp_path: Path
) -> None:
    root, _ = small_dataset
    args = [
        "augment",
        "--method=crop",
        "--factor=2",
        "--source_repo_id=local/dough_test",
        f"--source_root={root}",
        "--output_repo_id=someone/dough_crop",
        "--output_root=crop",
        "--push_to_hub=true",
    ]
    line = _run_refused(args, tmp_path, "offline")
    assert "lerobot-dough augment: error: cannot push 'someone/dough_crop'" in line and "offline mode" in line


def test_the_token_is_checked_with_the_hub(monkeypatch: pytest.MonkeyPatch) -> None:
    """Past the local checks, ``whoami`` decides (replaced here: tests stay off the network)."""
    monkeypatch.setattr(hub_constants, "HF_HUB_OFFLINE", False)
    monkeypatch.setenv("HF_HUB_OFFLINE", "0")
    monkeypatch.setenv("HF_TOKEN", "hf_test_token")
    monkeypatch.setattr(
        HfApi, "whoami", lambda self, token=None, cache=False: {"name": "alice", "orgs": [{"name": "lab"}]}
    )
    assert check_hub_push("alice/dough") == check_hub_push("lab/dough") == "alice"
    with pytest.raises(
        HubPushError, match=r"belongs to 'alice', who cannot write to 'bob' \(choose --repo_id=alice/dough\)"
    ):
        check_hub_push("bob/dough")

    class Rejected(Exception):
        response = type("Response", (), {"status_code": 401})()

    def rejected(self, token=None, cache=False):
        raise Rejected("401 Client Error: Unauthorized")

    monkeypatch.setattr(HfApi, "whoami", rejected)
    with pytest.raises(HubPushError, match="the Hub rejects the token"):
        check_hub_push("alice/dough")

    def unreachable(self, token=None, cache=False):
        raise ConnectionError("Name or service not known\nmore detail")

    monkeypatch.setattr(HfApi, "whoami", unreachable)
    with pytest.raises(
        HubPushError, match=r"cannot be reached to check the token \(Name or service not known\)$"
    ):
        check_hub_push("alice/dough")
