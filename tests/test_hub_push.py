"""Every push is checked before the work, and a push that fails after it keeps the result and says how to push.

The console scripts run as a user types them, in a subprocess. Offline (``HF_HUB_OFFLINE=1``) each push is
refused in one ``error:`` line with exit 2 before anything is written: ``lerobot-dough train`` and LeRobot's own
``lerobot-train`` (through the IQL config's hooks). Past the check, the "Hub" is a local HTTP server the test
starts: it knows the token (``whoami``) but refuses every write, so the upload fails after the work; the command
exits 1 with one line naming the folder it kept and the command that pushes it later.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent
DOUGH = str(BIN / "lerobot-dough")
#: Where huggingface_hub finds a token besides HF_HOME (cleared, then set per case).
TOKEN_VARIABLES = ("HF_TOKEN", "HUGGING_FACE_HUB_TOKEN", "HF_TOKEN_PATH", "HF_OIDC_RESOURCE", "HF_ENDPOINT")


def _env(tmp_path: Path, endpoint: str | None = None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in TOKEN_VARIABLES}
    env.update(OMP_NUM_THREADS="1", MPLBACKEND="Agg", HF_DATASETS_OFFLINE="1", HF_TOKEN="hf_test_token")
    env["HF_LEROBOT_HOME"] = str(tmp_path / "lerobot_home")
    env["HF_HOME"] = str(tmp_path / "hf_home")  # no saved login
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"  # as in a shell with the environment active
    if endpoint is None:
        env["HF_HUB_OFFLINE"] = "1"
    else:  # the test's own server on the loopback interface: still no network
        env.update(HF_HUB_OFFLINE="0", HF_ENDPOINT=endpoint, HF_HUB_DISABLE_TELEMETRY="1")
    return env


def _run(
    args: list[str], cwd: Path, env: dict[str, str], timeout: float = 600
) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def _one_error_line(proc: subprocess.CompletedProcess, code: int) -> str:
    assert proc.returncode == code, (proc.returncode, proc.stdout[-2000:], proc.stderr[-4000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-4000:]
    errors = [line for line in proc.stderr.splitlines() if ": error: " in line]
    assert len(errors) == 1, proc.stderr[-4000:]
    return errors[0]


def test_lerobot_dough_train_refuses_a_push_it_cannot_make_before_training(tmp_path: Path) -> None:
    args = [
        DOUGH,
        "train",
        "--dataset.repo_id=local/dough_src",
        "--dataset.root=outputs/data/dough_src",
        "--output_dir=outputs/train/iql_fast",
        "--policy.push_to_hub=true",
        "--policy.repo_id=someone/iql",
    ]
    line = _one_error_line(_run(args, tmp_path, _env(tmp_path)), 2)
    assert line == (
        "lerobot-dough train: error: cannot push 'someone/iql' to the Hub: offline mode is on (HF_HUB_OFFLINE); "
        "unset it or pass --policy.push_to_hub=false"
    )
    assert not (tmp_path / "outputs").exists()  # before the dataset is read or a folder made


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (
            ["--policy.repo_id=someone/iql"],
            "cannot push 'someone/iql' to the Hub: offline mode is on (HF_HUB_OFFLINE); unset it or pass "
            "--policy.push_to_hub=false",
        ),
        ([], "--policy.push_to_hub=true needs --policy.repo_id=<user or organisation>/<name>, or pass"),
    ],
)
def test_lerobot_train_refuses_a_push_before_the_first_step(
    tmp_path: Path, flags: list[str], message: str
) -> None:
    """LeRobot's trainer would train to the end and then fail (OfflineModeIsEnabled); now it stops first."""
    args = [
        str(BIN / "lerobot-train"),
        "--policy.type=iql",
        "--policy.push_to_hub=true",
        *flags,
        "--dataset.repo_id=local/dough_src",
        "--dataset.root=outputs/data/dough_src",
        "--output_dir=outputs/train/iql",
        "--steps=2",
    ]
    line = _one_error_line(_run(args, tmp_path, _env(tmp_path)), 2)
    assert line.startswith("lerobot-train: error: ") and message in line, line
    assert not (tmp_path / "outputs").exists()


class _RefusingHub(BaseHTTPRequestHandler):
    """The Hub's API as far as the push needs it: the token is known, every write is refused."""

    def _reply(self, status: int, body: dict) -> None:
        data = json.dumps(body).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def do_GET(self) -> None:
        if self.path.startswith("/api/whoami"):
            self._reply(200, {"type": "user", "name": "someone", "orgs": []})
        else:
            self._reply(404, {"error": "not found"})

    def do_POST(self) -> None:
        self._reply(403, {"error": "this test's Hub accepts no writes"})

    do_PUT = do_POST

    def log_message(self, *args: object) -> None:
        pass


@pytest.fixture
def refusing_hub() -> Iterator[str]:
    server = ThreadingHTTPServer(("127.0.0.1", 0), _RefusingHub)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()


@pytest.mark.slow
def test_a_failed_push_after_the_work_keeps_it_and_names_the_push_command(
    tmp_path: Path, refusing_hub: str
) -> None:
    env = _env(tmp_path, refusing_hub)
    collect = [
        DOUGH,
        "collect",
        "--repo_id=someone/dough",
        "--root=ds",
        "--goals=[block]",
        "--max_steps=2",
        "--workers=1",
        "--push_to_hub=true",
    ]
    line = _one_error_line(_run(collect, tmp_path, env), 1)
    assert line.startswith("lerobot-dough collect: error: pushing 'someone/dough' to the Hub failed (403"), (
        line
    )
    later = line.split("push it later with `", 1)[1].rstrip("`")
    assert later == f"lerobot-dough push --repo_id=someone/dough --root={tmp_path / 'ds'}"
    assert (tmp_path / "ds" / "meta" / "info.json").is_file() and (tmp_path / "ds" / "README.md").is_file()

    # The named command reads the kept dataset and gets to the same upload (refused again here).
    again = _one_error_line(_run(shlex.split(later), tmp_path, env), 1)
    assert again.startswith("lerobot-dough push: error: pushing 'someone/dough' to the Hub failed (403"), (
        again
    )

    train = [
        DOUGH,
        "train",
        "--dataset.repo_id=someone/dough",
        "--dataset.root=ds",
        "--output_dir=run",
        "--steps=2",
        "--log_freq=1",
        "--eval_freq=0",
        "--test_fraction=0",
        "--policy.device=cpu",
        "--policy.push_to_hub=true",
        "--policy.repo_id=someone/iql",
    ]
    line = _one_error_line(_run(train, tmp_path, env), 1)
    kept = (
        tmp_path / "run" / "checkpoints" / "000002" / "pretrained_model"
    )  # the step's folder (last links it)
    assert line.startswith("lerobot-dough train: error: pushing the policy to 'someone/iql' failed (403"), (
        line
    )
    assert line.endswith(f"push it later with `hf upload someone/iql {kept} --repo-type=model`"), line
    assert (kept / "model.safetensors").is_file() and (kept / "README.md").is_file()
