"""Resumable HTTP downloads with the standard library, and a byte progress bar on stderr.

:func:`fetch` streams a URL into a partial file. When that file already holds bytes (an
earlier, interrupted call), it asks for the rest with ``Range: bytes=<n>-``: a ``206`` answer is
appended, a ``200`` (a server that ignores ranges) starts the file over, and a ``416`` (nothing
left to send) means the file is complete when its size is the total the server names. The final
size is checked against ``Content-Length`` / the ``Content-Range`` total. Every failure is one
:class:`FetchError` line naming the URL; the partial file stays for the next call to resume.
"""

from __future__ import annotations

import errno
import http.client
import re
import shutil
import sys
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import IO, BinaryIO

from zsrl_bench.core.errors import UserError

CHUNK = 1 << 20  # bytes read and written at a time
TIMEOUT_S = 60  # a stalled connection fails after this long instead of hanging
USER_AGENT = "zsrl-bench"
_CONTENT_RANGE = re.compile(r"bytes\s+(?:(\d+)-\d+|\*)/(\d+|\*)")
_NO_SPACE = (errno.ENOSPC, errno.EDQUOT)


class FetchError(UserError):
    """A download failed (network, HTTP status, disk); the message names the URL or file."""


@dataclass(frozen=True)
class Fetched:
    """What a :func:`fetch` call did: the file's final size and the bytes this call received."""

    size: int
    received: int
    resumed_from: int


def human_bytes(n: float) -> str:
    """``n`` bytes in decimal units (B, kB, MB, GB), as download tools print them."""
    if abs(n) < 1000:
        return f"{n:.0f} B"
    for unit in ("kB", "MB"):
        n /= 1000
        if abs(n) < 1000:
            return f"{n:.1f} {unit}"
    return f"{n / 1000:.2f} GB"


class Progress:
    """Bytes done / total and the rate of this session, on one line of ``stream``.

    On a terminal the line is redrawn in place at most every ``every_s`` seconds; elsewhere (a
    log file, a test) a new line is printed at most every ``log_every_s`` seconds, so logs stay
    short. :meth:`close` prints the final line (or, after a failure, just ends the line).
    """

    def __init__(self, label: str, total: int | None, start: int = 0,
                 stream: IO[str] | None = None, every_s: float = 0.2,
                 log_every_s: float = 10.0) -> None:
        self.label, self.total, self.start = label, total, start
        self.stream = stream if stream is not None else sys.stderr
        tty = getattr(self.stream, "isatty", lambda: False)()
        self.tty = bool(tty)
        self.every_s = every_s if self.tty else log_every_s
        self.began = time.monotonic()
        self.shown_at = self.began
        self.drawn = False
        self.done = start

    def text(self) -> str:
        elapsed = max(time.monotonic() - self.began, 1e-9)
        rate = (self.done - self.start) / elapsed
        if self.total:
            share = f" ({100 * self.done / self.total:.0f}%)"
            sizes = f"{human_bytes(self.done)} / {human_bytes(self.total)}{share}"
        else:
            sizes = human_bytes(self.done)
        return f"{self.label}: {sizes}, {human_bytes(rate)}/s"

    def update(self, done: int) -> None:
        self.done = done
        now = time.monotonic()
        if now - self.shown_at < self.every_s:
            return
        self.shown_at = now
        self._show()

    def _show(self) -> None:
        if self.tty:
            self.stream.write(f"\r{self.text()}\033[K")  # \033[K clears a longer old line
        else:
            self.stream.write(self.text() + "\n")
        self.stream.flush()
        self.drawn = True

    def close(self, ok: bool) -> None:
        if ok:
            self._show()
        if self.tty and self.drawn:
            self.stream.write("\n")
            self.stream.flush()


def _open(url: str, start: int) -> http.client.HTTPResponse:
    headers = {"User-Agent": USER_AGENT}
    if start:
        headers["Range"] = f"bytes={start}-"
    try:
        return urllib.request.urlopen(urllib.request.Request(url, headers=headers),
                                      timeout=TIMEOUT_S)
    except urllib.error.HTTPError:
        raise  # the caller reads its status (416 is not a failure when resuming)
    except urllib.error.URLError as err:
        if url.startswith("file:"):  # a local mirror: no network involved
            raise FetchError(f"cannot read {url} ({err.reason}); check the path") from None
        raise FetchError(f"cannot reach {url} ({err.reason}); check the network connection "
                         f"(or a proxy) and rerun") from None
    except (OSError, http.client.HTTPException) as err:  # e.g. a timeout before any answer
        raise FetchError(f"cannot reach {url} ({type(err).__name__}: {err}); check the network "
                         f"connection and rerun") from None


def _content_range(header: str | None) -> tuple[int | None, int | None]:
    """(first byte, total size) of a ``Content-Range`` header; None where not given."""
    match = _CONTENT_RANGE.match(header or "")
    if not match:
        return None, None
    first, total = match.groups()
    return (int(first) if first else None), (int(total) if total != "*" else None)


def _int(value: str | None) -> int | None:
    try:
        return int(value) if value is not None else None
    except ValueError:
        return None


def _check_space(folder: Path, need: int | None, url: str) -> None:
    if need is None:
        return
    free = shutil.disk_usage(folder).free
    if free < need:
        raise FetchError(f"not enough disk space in {folder} for {url}: it needs "
                         f"{human_bytes(need)} more, {human_bytes(free)} are free; free space "
                         f"(or use another disk), then rerun")


def _write(out: BinaryIO, chunk: bytes) -> None:
    """The one place downloaded bytes reach the disk (a test makes it fail as a full disk)."""
    out.write(chunk)


def _copy(response: http.client.HTTPResponse, part: Path, mode: str, url: str,
          progress: Progress) -> None:
    """Append (``ab``) or write (``wb``) the response body to ``part``."""
    done = progress.done
    with part.open(mode) as out:
        while True:
            try:
                chunk = response.read(CHUNK)
            except (OSError, http.client.HTTPException) as err:
                raise FetchError(f"the download of {url} stopped after {human_bytes(done)} "
                                 f"({type(err).__name__}: {err}); rerun the same command to "
                                 f"resume from {part}") from None
            if not chunk:
                return
            try:
                _write(out, chunk)
            except OSError as err:
                if err.errno in _NO_SPACE:
                    raise FetchError(f"no space left on the device while writing {part} "
                                     f"({human_bytes(done)} of {url} so far); free space and "
                                     f"rerun the same command to resume") from None
                raise
            done += len(chunk)
            progress.update(done)


def fetch(url: str, part: Path, label: str, stream: IO[str] | None = None) -> Fetched:
    """Download ``url`` into ``part``, resuming from the bytes ``part`` already holds.

    Returns when ``part`` holds the whole file. Free space is checked against the bytes still to
    come before any is written.
    """
    part.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(3):  # a resume can turn into one restart (200, a bad range, a longer file)
        have = part.stat().st_size if part.is_file() else 0
        try:
            response = _open(url, have)
        except urllib.error.HTTPError as err:
            with err:
                first, total = _content_range(err.headers.get("Content-Range"))
            if err.code == 416 and have:
                if total == have:  # the partial file is already the whole file
                    return Fetched(size=have, received=0, resumed_from=have)
                part.unlink()  # longer than the file, or no size named: start over
                continue
            raise FetchError(f"{url}: HTTP {err.code} {err.reason}; check the URL (and the "
                             f"domain and dataset names in it)") from None
        with response:
            status = response.status or 200  # file:// URLs have no status
            first, total = _content_range(response.headers.get("Content-Range"))
            if status == 206 and have:
                if first != have:
                    part.unlink()  # the server sent another range than asked for
                    continue
                start, mode = have, "ab"
            else:  # the whole file: a plain answer, or a server that ignores ranges
                start, mode = 0, "wb"
                total = _int(response.headers.get("Content-Length"))
            _check_space(part.parent, None if total is None else total - start, url)
            progress = Progress(label, total, start, stream)
            size = None
            try:
                _copy(response, part, mode, url, progress)
                size = part.stat().st_size
            finally:  # the last line of the bar only for a whole file
                progress.close(size is not None and total in (None, size))
        if total is not None and size != total:  # the connection closed early, without an error
            raise FetchError(f"the download of {url} stopped after {human_bytes(size or 0)} of "
                             f"{human_bytes(total)}; rerun the same command to resume from "
                             f"{part}")
        return Fetched(size=size, received=size - start, resumed_from=start)
    raise FetchError(f"{url}: the server's answers to a resumed download do not fit together; "
                     f"delete {part} and rerun")
