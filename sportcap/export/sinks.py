"""Where the viewer libraries' writers put their bytes, so that a failed write is an error here.

rerun-sdk 0.41's file sink logs a write error (disk full) on stderr instead of raising it, and
after one its flush, `disconnect()` and the process's exit all wait forever. foxglove-sdk raises
on close, but only "attempted another write after a write method failed", having printed a line
per message logged after the failure. Neither says which OS error it was. So both write through
Python, which raises the OSError with its errno and file name:

- `RrdPipe`: rerun's file sink writes into a named pipe, and a thread copies the pipe into the
  file. After an OSError it keeps reading (dropping the bytes), so rerun always finishes, and
  `finish()` raises the OSError as an OutputError.
- `GuardedFile`: the file object foxglove's MCAP writer writes to (foxglove-sdk takes any object
  with write, seek and flush). The first OSError is kept and later writes are dropped without a
  word; `check()` raises it.

What it costs, `python tools/bench_sinks.py` (300 synthetic frames of 2,000 points and 22
players, the two ways alternated): session.rrd 0.99 times the time rerun takes writing the file
itself, result.mcap 1.04 times foxglove's, with the same bytes.
"""

from __future__ import annotations

import os
import secrets
import threading

from sportcap.atomic import output_error

_BLOCK = 1 << 20


class RrdPipe:
    """A named pipe beside `path` for a rerun file sink (`recording.save(pipe.fifo)`), copied
    into `path` by a thread. Create it before the sink opens it; call `finish()` after the
    recording is disconnected (it raises OutputError for the first write error), or `abort()`."""

    def __init__(self, path: str | os.PathLike, name: str | os.PathLike | None = None):
        self.path = os.fspath(path)
        self.name = os.fspath(name if name is not None else path)  # the file errors name
        self.fifo = f"{self.path}.{secrets.token_hex(4)}.fifo"
        self.error: OSError | None = None
        self.bytes = 0
        os.mkfifo(self.fifo, 0o600)
        self._out = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._thread = threading.Thread(target=self._copy, name="sportcap-rrd-pipe", daemon=True)
        self._thread.start()

    def _copy(self) -> None:
        fd = os.open(self.fifo, os.O_RDONLY)  # waits for the sink to open the pipe
        try:
            while block := os.read(fd, _BLOCK):
                self.bytes += len(block)
                if self.error is not None:
                    continue  # drop it: rerun must be able to finish
                try:
                    view = memoryview(block)
                    while view:
                        view = view[os.write(self._out, view):]
                except OSError as e:
                    self.error = OSError(e.errno, e.strerror, self.name)
        finally:
            os.close(fd)

    def finish(self) -> None:
        """Wait for the copy to end (the sink closed the pipe) and sync the file; OutputError for
        the first write error."""
        self._thread.join()
        try:
            if self.error is None:
                try:
                    os.fsync(self._out)
                except OSError as e:
                    self.error = OSError(e.errno, e.strerror, self.name)
        finally:
            self._close()
        if self.error is not None:
            raise output_error(self.error) from None

    def abort(self) -> None:
        """Stop waiting for the sink (opens the pipe's write end if it never was) and close."""
        if self._thread.is_alive():
            try:
                fd = os.open(self.fifo, os.O_WRONLY | os.O_NONBLOCK)
                os.close(fd)
            except OSError:  # the sink holds it open, or the reader is gone
                pass
            self._thread.join(timeout=5)
        self._close()

    def _close(self) -> None:
        if self._out is not None:
            os.close(self._out)
            self._out = None
        try:
            os.unlink(self.fifo)
        except FileNotFoundError:
            pass


class GuardedFile:
    """A binary file for a library writer: the first OSError is kept (`close()` and `check()`
    raise it as an OutputError naming `name`) and every later write is dropped while the position
    moves on as if it were written, so the library never sees a failure it would report as
    something else."""

    def __init__(self, path: str | os.PathLike, name: str | os.PathLike | None = None):
        self.name = os.fspath(name if name is not None else path)
        self.error: OSError | None = None
        self._f = open(path, "xb", buffering=1 << 20)  # noqa: SIM115 - open until close(), like the file it stands for
        self._pos = self._end = 0  # where the library believes it is, once writes are dropped

    def _fail(self, e: OSError) -> None:
        if self.error is None:
            self.error = OSError(e.errno, e.strerror, self.name)
            self._pos = self._end = self._f.tell() if not self._f.closed else 0

    def write(self, data) -> int:
        n = memoryview(data).nbytes
        if self.error is None:
            try:
                self._f.write(data)
                return n
            except OSError as e:
                self._fail(e)
        self._pos += n
        self._end = max(self._end, self._pos)
        return n

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        if self.error is None:
            try:
                return self._f.seek(offset, whence)
            except OSError as e:  # a seek flushes the buffer first
                self._fail(e)
        self._pos = offset + (0, self._pos, self._end)[whence]
        return self._pos

    def tell(self) -> int:
        return self._f.tell() if self.error is None else self._pos

    def flush(self) -> None:
        if self.error is None:
            try:
                self._f.flush()
            except OSError as e:
                self._fail(e)

    def close(self) -> None:
        """Flush and sync the file, then close it; OutputError for the first write error."""
        self.flush()
        if self.error is None:
            try:
                os.fsync(self._f.fileno())
            except OSError as e:
                self._fail(e)
        self.discard()
        self.check()

    def check(self) -> None:
        if self.error is not None:
            raise output_error(self.error) from None

    def discard(self) -> None:
        """Close without raising (the writer is already failing)."""
        try:
            self._f.close()
        except OSError as e:  # the buffer's last flush
            self._fail(e)
