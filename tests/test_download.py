"""``zsrl download``: ExORL zips from a local HTTP server (resume, corrupt zips, 404, full disk, no
network) and Minari through a stand-in for its API; every failure is one line on stderr."""

from __future__ import annotations

import errno
import io
import os
import shutil
import socket
import threading
import zipfile
from collections import namedtuple
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest

from zsrl_bench.cli.app import main
from zsrl_bench.data import download, fetch
from zsrl_bench.data.exorl import episode_name, write_episode

LENGTHS = (40, 30, 50)  # transitions per episode of the served walker zip


class Server:
    """A local HTTP server for files in ``files`` ({path: bytes}): Range requests (206, 416),
    404 for other paths, ``cut_after`` (send that many body bytes once, then close),
    ``ignore_range`` (answer 200 with the whole file), and counts of the body bytes it sent."""

    def __init__(self) -> None:
        self.files: dict[str, bytes] = {}
        self.sent = 0
        self.requests: list[tuple[str, str | None]] = []  # (path, Range header)
        self.cut_after: int | None = None
        self.ignore_range = False
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                asked = self.headers.get("Range")
                server.requests.append((self.path, asked))
                body = server.files.get(self.path)
                if body is None:
                    self.send_error(404, "Not Found")
                    return
                start = 0
                if asked and not server.ignore_range:
                    start = int(asked.removeprefix("bytes=").split("-")[0])
                    if start >= len(body):
                        self.send_response(416)
                        self.send_header("Content-Range", f"bytes */{len(body)}")
                        self.send_header("Content-Length", "0")
                        self.end_headers()
                        return
                    self.send_response(206)
                    self.send_header("Content-Range", f"bytes {start}-{len(body) - 1}/{len(body)}")
                else:
                    self.send_response(200)
                self.send_header("Content-Length", str(len(body) - start))
                self.end_headers()
                chunk = body[start:]
                if server.cut_after is not None:  # the connection drops mid-body, once
                    chunk, server.cut_after = chunk[:server.cut_after], None
                server.sent += len(chunk)  # before the write: the client may finish first
                self.wfile.write(chunk)

            def log_message(self, *args: object) -> None:  # keep pytest's output clean
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def episode(length: int, rng: np.random.Generator, obs_dim: int = 24) -> dict[str, np.ndarray]:
    """A walker-shaped ExORL episode (o=24, a=6, p=18) of ``length`` transitions."""
    rows = length + 1
    action = rng.uniform(-1, 1, (rows, 6)).astype(np.float32)
    action[0] = 0
    reward = rng.uniform(0, 1, (rows, 1)).astype(np.float32)
    reward[0] = 0
    return {"observation": rng.normal(size=(rows, obs_dim)).astype(np.float32), "action": action,
            "reward": reward, "discount": np.ones((rows, 1), np.float32),
            "physics": rng.normal(size=(rows, 18))}


def exorl_zip(folder: Path, lengths: tuple[int, ...] = LENGTHS, obs_dim: int = 24) -> bytes:
    """The bytes of an ExORL-layout zip (buffer/*.npz, video/) of walker episodes."""
    rng = np.random.default_rng(0)
    for i, length in enumerate(lengths):
        write_episode(folder / "buffer" / episode_name(i, length), episode(length, rng, obs_dim))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted((folder / "buffer").iterdir()):
            archive.write(path, f"buffer/{path.name}")
        archive.writestr("video/0.mp4", b"not needed")
    return out.getvalue()


@pytest.fixture(scope="module")
def walker_zip(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    return exorl_zip(tmp_path_factory.mktemp("zip"))


@pytest.fixture
def server(walker_zip: bytes) -> Iterator[Server]:
    running = Server()
    running.files["/walker/rnd.zip"] = walker_zip
    yield running
    running.close()


def cli(capsys, *args: str) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def error_line(capsys, *args: str) -> str:
    """Run ``zsrl args``; expect exit code 2 and one error line on stderr (no traceback), after
    at most the progress bar's line of a finished download; return the error line."""
    code, _, err = cli(capsys, *args)
    *before, line = err.strip().splitlines()
    assert code == 2 and "Traceback" not in err, err
    assert line.startswith("zsrl download: error: "), err
    assert all(b.startswith("exorl walker/") and b.endswith("/s") for b in before), err
    return line


def exorl_args(server: Server, root: Path, *extra: str) -> list[str]:
    return ["download", "exorl", "domain=walker", "dataset=rnd", f"data_root={root}",
            f"base_url={server.url}", *extra]


def leftovers(root: Path) -> list[str]:
    """Everything under <root>/exorl/walker (partial and temp files included)."""
    folder = root / "exorl" / "walker"
    return sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []


def test_download_counts_episodes_and_the_data_loads(capsys, server, walker_zip, tmp_path):
    from zsrl_bench.data.dataset import load_raw
    from zsrl_bench.envs import get_domain

    code, out, err = cli(capsys, *exorl_args(server, tmp_path))
    assert code == 0, err
    path = tmp_path / "exorl" / "walker" / "rnd"
    assert f"3 episodes, {sum(LENGTHS)} transitions at {path}" in out
    assert "exorl walker/rnd: " in err and "100%" in err  # the progress bar's last line
    assert server.sent == len(walker_zip)
    assert leftovers(tmp_path) == ["rnd"]  # no zip, partial file or temp folder left
    assert sorted(p.name for p in path.iterdir()) == ["buffer"]  # video/ is not unpacked
    raw = load_raw(path, get_domain("walker").spec)
    assert raw.num_episodes == 3 and len(raw.observations) == sum(LENGTHS) + 3

    requests = len(server.requests)
    code, out, _ = cli(capsys, *exorl_args(server, tmp_path))
    assert code == 0 and "already at" in out and "nothing to do" in out
    assert f"3 episodes, {sum(LENGTHS)} transitions" in out
    assert len(server.requests) == requests  # the second run asked the server nothing


def test_url_from_the_environment_and_a_list_of_datasets(capsys, server, walker_zip, tmp_path,
                                                         monkeypatch):
    server.files["/walker/proto.zip"] = walker_zip
    monkeypatch.setenv(download.EXORL_URL_ENV, server.url + "/")
    code, out, err = cli(capsys, "download", "exorl", "dataset=[rnd,proto]",
                         f"data_root={tmp_path}")
    assert code == 0, err
    assert [p for p, _ in server.requests] == ["/walker/rnd.zip", "/walker/proto.zip"]
    assert leftovers(tmp_path) == ["proto", "rnd"]
    assert download.exorl_url("walker", "rnd") == f"{server.url}/walker/rnd.zip"
    monkeypatch.delenv(download.EXORL_URL_ENV)
    assert download.exorl_url("jaco", "aps") == "https://dl.fbaipublicfiles.com/exorl/jaco/aps.zip"
    pairs = download.exorl_pairs(["walker", "quadruped"], "all")
    assert len(pairs) == 18 and pairs[0] == ("walker", "aps") and pairs[-1] == ("quadruped", "smm")


def test_a_cut_download_resumes_where_it_stopped(capsys, server, walker_zip, tmp_path):
    cut = len(walker_zip) // 3
    server.cut_after = cut
    line = error_line(capsys, *exorl_args(server, tmp_path))
    part = tmp_path / "exorl" / "walker" / ".rnd.zip.part"
    assert "stopped after" in line and "rerun the same command to resume" in line, line
    assert f"{server.url}/walker/rnd.zip" in line and "by hand" in line
    assert part.stat().st_size == cut and leftovers(tmp_path) == [".rnd.zip.part"]
    code, out, err = cli(capsys, *exorl_args(server, tmp_path))
    assert code == 0, err
    assert server.requests[-1] == ("/walker/rnd.zip", f"bytes={cut}-")
    assert server.sent == len(walker_zip)  # the first third was not sent again
    assert "3 episodes" in out and leftovers(tmp_path) == ["rnd"]


def test_a_server_ignoring_ranges_restarts_and_416_means_complete(capsys, server, walker_zip,
                                                                  tmp_path):
    folder = tmp_path / "exorl" / "walker"
    folder.mkdir(parents=True)
    (folder / ".rnd.zip.part").write_bytes(walker_zip[:1000])
    server.ignore_range = True  # a 200 answer to a Range request: the whole file again
    assert cli(capsys, *exorl_args(server, tmp_path))[0] == 0
    assert server.sent == len(walker_zip) and leftovers(tmp_path) == ["rnd"]

    other = tmp_path / "other"
    (other / "exorl" / "walker").mkdir(parents=True)
    (other / "exorl" / "walker" / ".rnd.zip.part").write_bytes(walker_zip)  # complete already
    server.ignore_range, server.sent = False, 0
    assert cli(capsys, *exorl_args(server, other))[0] == 0
    assert server.sent == 0 and leftovers(other) == ["rnd"]  # 416: nothing left to send


@pytest.mark.parametrize("damage", ["garbage", "crc", "no_episodes"])
def test_a_corrupt_zip_is_deleted_and_nothing_lands(capsys, server, walker_zip, tmp_path, damage):
    if damage == "garbage":
        body = b"<html>not a zip</html>" * 100
    elif damage == "crc":  # flip a byte inside the first member's data
        body = bytearray(walker_zip)
        with zipfile.ZipFile(io.BytesIO(walker_zip)) as archive:
            info = archive.infolist()[0]
        body[info.header_offset + 30 + len(info.filename) + 200] ^= 0xFF
        body = bytes(body)
    else:
        out = io.BytesIO()
        with zipfile.ZipFile(out, "w") as archive:
            archive.writestr("readme.txt", "hello")
        body = out.getvalue()
    server.files["/walker/rnd.zip"] = body
    line = error_line(capsys, *exorl_args(server, tmp_path))
    expected = "holds no buffer/*.npz episodes" if damage == "no_episodes" else "is corrupt"
    assert expected in line and "the zip was deleted: rerun the same command" in line, line
    assert leftovers(tmp_path) == []  # no dataset folder, zip or temp folder


def test_episodes_of_another_domain_are_refused(capsys, server, tmp_path):
    server.files["/walker/rnd.zip"] = exorl_zip(tmp_path / "src", obs_dim=78)
    line = error_line(capsys, *exorl_args(server, tmp_path / "data"))
    assert "not walker's" in line and "observation (41, 78); walker's width is 24" in line, line
    assert leftovers(tmp_path / "data") == []


def test_http_404_names_the_url(capsys, server, tmp_path):
    line = error_line(capsys, *exorl_args(server, tmp_path, "dataset=smm"))
    assert line.startswith("zsrl download: error: ")
    assert f"{server.url}/walker/smm.zip: HTTP 404" in line, line
    assert f"unzip it so that {tmp_path / 'exorl' / 'walker' / 'smm'}/buffer/ holds" in line
    assert leftovers(tmp_path) == []


def test_not_enough_disk_fails_before_writing(capsys, server, tmp_path, monkeypatch):
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**6, 10**6 - 100, 100))
    line = error_line(capsys, *exorl_args(server, tmp_path))
    assert "not enough disk space" in line and "100 B are free" in line, line
    assert leftovers(tmp_path) == []  # not even a partial file


def test_a_zip_that_cannot_be_unpacked_is_kept_and_not_downloaded_again(capsys, server, tmp_path,
                                                                        monkeypatch):
    usage, real = namedtuple("usage", "total used free"), shutil.disk_usage
    answers = iter([10**12, 100])  # room for the download, not for the unpacked episodes
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(0, 0, next(answers)))
    line = error_line(capsys, *exorl_args(server, tmp_path))
    assert "not enough disk space" in line and "to unpack .rnd.zip" in line, line
    assert "so a rerun downloads nothing" in line and leftovers(tmp_path) == [".rnd.zip"]
    monkeypatch.setattr(shutil, "disk_usage", real)
    requests = len(server.requests)
    code, out, err = cli(capsys, *exorl_args(server, tmp_path))
    assert code == 0 and "unpacked the zip an earlier run downloaded" in out, err
    assert len(server.requests) == requests and leftovers(tmp_path) == ["rnd"]


def test_a_full_disk_while_writing_keeps_the_partial_file(capsys, server, tmp_path, monkeypatch):
    def full(out, chunk):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(fetch, "_write", full)
    line = error_line(capsys, *exorl_args(server, tmp_path))
    assert "no space left on the device while writing" in line and "free space" in line, line
    assert leftovers(tmp_path) == [".rnd.zip.part"]  # kept for the resume; no dataset folder


def test_ctrl_c_keeps_the_partial_file_for_a_resume(capsys, server, walker_zip, tmp_path,
                                                   monkeypatch):
    real_write, calls = fetch._write, []

    def write_then_stop(out, chunk):
        if calls:
            raise KeyboardInterrupt
        calls.append(len(chunk))
        real_write(out, chunk[:5000])

    monkeypatch.setattr(fetch, "_write", write_then_stop)
    monkeypatch.setattr(fetch, "CHUNK", 5000)
    code, _, err = cli(capsys, *exorl_args(server, tmp_path))
    assert code == 130 and err.strip() == ("zsrl download: interrupted; rerun the same command to "
                                           "resume (a download continues from its partial file)")
    assert leftovers(tmp_path) == [".rnd.zip.part"]
    monkeypatch.undo()
    assert cli(capsys, *exorl_args(server, tmp_path))[0] == 0
    assert server.requests[-1][1] == "bytes=5000-" and leftovers(tmp_path) == ["rnd"]


def test_no_network_is_one_line(capsys, tmp_path):
    with socket.socket() as probe:  # a port nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    line = error_line(capsys, "download", "exorl", "dataset=rnd", f"data_root={tmp_path}",
                      f"base_url=http://127.0.0.1:{port}")
    assert f"cannot reach http://127.0.0.1:{port}/walker/rnd.zip" in line, line
    assert "check the network" in line and "by hand" in line


def test_a_folder_that_is_not_a_dataset_is_left_alone(capsys, server, tmp_path):
    target = tmp_path / "exorl" / "walker" / "rnd"
    target.mkdir(parents=True)
    (target / "notes.txt").write_text("mine")
    line = error_line(capsys, *exorl_args(server, tmp_path))
    assert f"{target} exists but is not a dataset" in line and "move it aside" in line, line
    assert server.requests == [] and os.listdir(target) == ["notes.txt"]


def test_unknown_names(capsys, tmp_path):
    line = error_line(capsys, "download", "exorl", "domain=hopper", "dataset=rnd")
    assert ("unknown domain 'hopper'; known: walker, quadruped, jaco, point_mass_maze, cheetah, "
            "cartpole") in line
    line = error_line(capsys, "download", "exorl", "dataset=rndd")
    assert "unknown dataset 'rndd'" in line and "icm_apt" in line
    assert "dataset=<algorithm>" in error_line(capsys, "download", "exorl")
    assert "unknown source 'd4rl'" in error_line(capsys, "download", "d4rl", "dataset=x")


def test_progress_redraws_in_place_on_a_terminal(monkeypatch):
    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    stream = Terminal()
    bar = fetch.Progress("exorl walker/rnd", 2_000_000, start=500_000, stream=stream, every_s=0)
    bar.update(1_000_000)
    bar.close(ok=True)
    text = stream.getvalue()
    assert text.startswith("\rexorl walker/rnd: 1.0 MB / 2.0 MB (50%), ")
    assert text.endswith("2.0 MB (50%), " + text.rsplit(", ", 1)[1]) and text.endswith("\n")
    quiet = io.StringIO()  # not a terminal: no line until the end
    bar = fetch.Progress("x", 10, stream=quiet)
    bar.update(5)
    assert quiet.getvalue() == ""


def test_minari_downloads_through_its_api_into_the_loaders_folder(capsys, tmp_path, monkeypatch):
    import minari

    from zsrl_bench.data import kitchen_files

    calls = []

    def fake_download(dataset_id: str, force_download: bool = False) -> None:
        target = Path(os.environ["MINARI_DATASETS_PATH"])
        calls.append((dataset_id, target, force_download))
        (target / dataset_id / "data").mkdir(parents=True)
        (target / dataset_id / "data" / "main_data.hdf5").write_bytes(b"hdf5")

    monkeypatch.setattr(minari, "download_dataset", fake_download)
    monkeypatch.setenv("MINARI_DATASETS_PATH", "/elsewhere")
    code, out, err = cli(capsys, "download", "minari", "dataset=D4RL/kitchen/mixed-v2",
                         f"data_root={tmp_path}")
    assert code == 0, err
    assert calls == [("D4RL/kitchen/mixed-v2", tmp_path / "minari", False)]
    assert os.environ["MINARI_DATASETS_PATH"] == "/elsewhere"  # set for the call only
    expected = kitchen_files.minari_candidates("mixed", tmp_path)[0]
    assert expected.is_file() and f"downloaded to {expected}" in out
    code, out, _ = cli(capsys, "download", "minari", "dataset=mixed", f"data_root={tmp_path}")
    assert code == 0 and "nothing to do" in out and len(calls) == 1


def test_minari_network_failure_is_one_line(capsys, tmp_path, monkeypatch):
    import minari

    def offline(dataset_id: str, force_download: bool = False) -> None:
        raise ConnectionError("Max retries exceeded with url: /api/datasets")

    monkeypatch.setattr(minari, "download_dataset", offline)
    line = error_line(capsys, "download", "minari", "dataset=D4RL/kitchen/partial-v2",
                      f"data_root={tmp_path}")
    assert "minari could not download D4RL/kitchen/partial-v2 (Max retries exceeded" in line
    assert "check the network connection" in line and "minari download" in line
    assert str(tmp_path / "minari" / "D4RL" / "kitchen" / "partial-v2") in line
    line = error_line(capsys, "download", "minari", "dataset=kitchen")
    assert "is not a Minari dataset id" in line


def test_the_source_word_completes_and_the_data_layer_needs_no_torch() -> None:
    import subprocess
    import sys

    from zsrl_bench.cli.app import COMMANDS
    from zsrl_bench.cli.completion import completions

    assert completions("zsrl download exorl dom", list(COMMANDS)) == ["domain="]
    assert "base_url=" in completions("zsrl download exorl ", list(COMMANDS))
    code = "import sys, zsrl_bench.data.download; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.strip() == "False"
