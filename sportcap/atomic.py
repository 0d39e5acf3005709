"""Outputs that are whole or absent: files written under a temporary name and renamed, and result
folders committed as a set.

`atomic_path` is one file. `ResultSet` is a command's folder of outputs (`sportcap process`'s
tracks, recordings and summary.json): every file is written into a staging folder inside it,
then all are moved into place together with the marker file (summary.json) last, so the folder
holds either the previous complete result or the new complete one. A lock file with the
holder's pid keeps two runs out of one folder; what a killed run left (its staging folder, an
interrupted commit) is cleaned up by the next run into that folder. `check_not_inputs` refuses
an output path that is one of the command's inputs, which every command calls before it writes.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import secrets
import shutil
import zipfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from sportcap.errors import OutputError

NPZ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile)  # np.load on a missing, damaged or truncated .npz

STAGING_PREFIX = ".sportcap-staging-"
BACKUP_PREFIX = ".sportcap-backup-"
LOCK_NAME = ".sportcap.lock"
# what atomic_path and the streaming writers name their temporary files: .<name>.<pid>[-<hex>].tmp[<suffix>]
_TEMPORARY = re.compile(r"\..+\.(\d+)(-[0-9a-f]+)?\.tmp(\.[^.]+)?\Z")


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it replaces `path`, on error it is removed.

    The temporary name keeps the suffix (writers such as matplotlib pick the format from it).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def read_npz(path: str | os.PathLike, error: type[Exception], what: str) -> dict:
    """All arrays of an .npz, never unpickling; an unreadable file raises `error` naming it."""
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except NPZ_ERRORS as e:
        raise error(f"{path}: not a readable {what} ({library_reason(e)})") from None


def library_reason(e: Exception) -> str:
    """A library's error on a file it cannot load, in one line and without its advice to load it
    unsafely (numpy's "allow_pickle=True", torch's "weights_only=False": wrong for a file of
    unknown origin, which sportcap never unpickles)."""
    text = str(e)
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    advice = ("allow_pickle", "weights_only", "documentation of torch.load")
    keep = [ln for ln in lines if not any(w in ln for w in advice)]
    if "allow_pickle" in text or "Weights only load failed" in text:
        detail = f": {keep[0][:160]}" if keep else ""
        return f"it holds pickled Python objects, which are never loaded{detail}"
    return (keep or [type(e).__name__])[0][:200]


def check_shapes(data: dict, expected: dict, error: type[Exception], path) -> None:
    """Raise `error` naming `path` and the first array whose shape is not `expected[name]`, and
    when `timestamps_ns` (if expected) does not strictly increase."""
    import numpy as np

    for name, shape in expected.items():
        if data[name].shape != tuple(shape):
            raise error(f"{path}: {name} has shape {data[name].shape}, expected {tuple(shape)}")
    ts = data.get("timestamps_ns")
    if "timestamps_ns" in expected and len(ts) > 1 and np.any(np.diff(ts) <= 0):
        raise error(f"{path}: timestamps_ns do not increase")


def check_not_inputs(outputs: Iterable[str | os.PathLike], inputs: Iterable[str | os.PathLike | None]) -> None:
    """OutputError when an output path would replace or remove an input: the same path once
    symbolic links are resolved, or the same file under another name (inode). Inputs given as
    None are skipped; paths that do not exist yet are compared by name."""
    ins = []
    for i in inputs:
        if i is None:
            continue
        p = Path(i)
        ins.append((p, p.resolve(), _inode(p)))
    for o in outputs:
        out = Path(o)
        ro, node = out.resolve(), _inode(out)
        for given, resolved, inode in ins:
            if ro == resolved or (node is not None and node == inode):
                raise OutputError(f"{out}: is the input {given}; an output never replaces an input "
                                  "(choose another --out)")


def _inode(p: Path) -> tuple[int, int] | None:
    try:
        st = p.stat()
    except OSError:
        return None
    return st.st_dev, st.st_ino


def pid_alive(pid: int) -> bool:
    """Whether a process with this id runs on this machine (a zombie or another user's counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def output_error(e: OSError, path: str | os.PathLike | None = None) -> OutputError:
    """An OSError while writing as a one-line OutputError naming the file and the OS error."""
    if isinstance(e, OutputError):
        return e
    where = e.filename if e.filename is not None else path
    return OutputError(f"{where}: {e.strerror or e}" if where is not None else str(e.strerror or e))


class OutputLock:
    """`folder/.sportcap.lock`, held with flock(2) while a run writes the folder; it holds the
    holder's pid for the message another run gets. The kernel drops the lock when its process
    dies, so a lock file left by a killed run is taken over (and said so in `note`)."""

    def __init__(self, folder: str | os.PathLike):
        self.path = Path(folder) / LOCK_NAME
        self.note: str | None = None
        self._fd: int | None = None

    def acquire(self) -> OutputLock:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_pid(fd)
                os.close(fd)
                who = f"pid {holder}" if holder else "another process"
                raise OutputError(f"{self.path.parent}: another sportcap run ({who}) is writing here; wait for it "
                                  "to finish or choose another --out") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:  # else the holder removed the file between our open and flock: try again
                break
            os.close(fd)
        previous = _read_pid(fd)
        if previous and previous != os.getpid():
            self.note = (f"{self.path.parent}: took over the lock of an earlier run (pid {previous}) that is no longer "
                         "running")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass
        finally:
            os.close(self._fd)  # closing drops the flock
            self._fd = None


def _read_pid(fd: int) -> int | None:
    text = os.pread(fd, 32, 0).decode(errors="replace").strip()
    return int(text) if text.isdigit() else None


class ResultSet:
    """A folder of outputs committed as a whole; see the module docstring.

        result = ResultSet(out, inputs=[log, calibration])   # refuses outputs that are inputs
        with result.open():                                  # creates out, locks it, cleans up
            with TracksCsvWriter(result.path("tracks.csv")) as w:
                ...
            result.commit(json.dumps(summary))               # summary.json last

    `path(name)` gives the staging path of an output and adds it to the set; `commit` checks that
    each was written, writes the marker and moves the set into place, the previous result's files
    moved aside first and restored if anything fails. Leaving `open()` without a commit (an
    error, an interrupt) removes the staging folder and leaves the previous result untouched; a
    folder the run created is removed again if nothing else is in it. An OSError about one of its
    files comes out as a one-line OutputError naming the file's place in the folder. `notes`: what
    `open()` cleaned up, for the warnings.
    """

    def __init__(self, folder: str | os.PathLike, inputs: Iterable[str | os.PathLike | None] = (),
                 names: Iterable[str] = (), marker: str = "summary.json"):
        self.folder = Path(folder)
        self.marker = marker
        self.inputs = [i for i in inputs if i is not None]
        self.notes: list[str] = []
        self.staging: Path | None = None
        self._names: list[str] = []
        self._lock: OutputLock | None = None
        self._created = False
        self._committed = False
        check_not_inputs([self.folder / n for n in (*names, marker)], self.inputs)

    @contextmanager
    def open(self) -> Iterator[ResultSet]:
        try:
            self._created = not self.folder.exists()
            self.folder.mkdir(parents=True, exist_ok=True)
            self._lock = OutputLock(self.folder).acquire()
            if self._lock.note:
                self.notes.append(self._lock.note)
            self.notes += recover(self.folder, self.marker)
            self.staging = self.folder / f"{STAGING_PREFIX}{os.getpid()}-{secrets.token_hex(4)}"
            self.staging.mkdir()
        except OSError as e:
            self._close()
            raise output_error(e, self.folder) from None
        try:
            yield self
        except OSError as e:
            raise self._named(e) from None
        finally:
            self._close()

    def path(self, name: str) -> Path:
        """The staging path to write output `name` (a plain file name) to."""
        if self.staging is None:
            raise RuntimeError("ResultSet.path() before open()")
        if Path(name).name != name or name in (self.marker, LOCK_NAME):
            raise ValueError(f"{name!r} is not a file name an output can have")
        check_not_inputs([self.folder / name], self.inputs)
        if name not in self._names:
            self._names.append(name)
        return self.staging / name

    def leftovers(self, names: Iterable[str]) -> list[str]:
        """Of `names`, the files in the folder that this set does not write and the previous result
        did not list: the commit leaves them where they are."""
        listed = set(_listed_outputs(self.folder / self.marker))
        return sorted(n for n in names if n not in self._names and n not in listed and (self.folder / n).exists())

    def _named(self, e: OSError) -> OSError:
        """The error with its staging path given as the output's place in the folder (the staging
        folder is gone by the time anyone reads the message)."""
        staging = f"{self.staging}{os.sep}" if self.staging is not None else None
        if staging is None or staging not in f"{e} {e.filename}":
            return e
        if isinstance(e, OutputError):
            return OutputError(str(e).replace(staging, f"{self.folder}{os.sep}"))
        return OutputError(f"{str(e.filename).replace(staging, f'{self.folder}{os.sep}')}: {e.strerror or e}")

    def commit(self, marker_text: str) -> None:
        """Write the marker (summary.json) and move the set into place (module docstring)."""
        for name in self._names:
            if not (self.staging / name).is_file():
                raise OutputError(f"{self.folder / name}: its writer finished without writing it")
        try:
            for name in self._names:
                _fsync(self.staging / name)
        except OSError as e:
            raise output_error(e) from None
        try:
            _write_synced(self.staging / self.marker, marker_text)
        except OSError as e:
            raise OutputError(f"{self.folder / self.marker}: {e.strerror or e}") from None
        replaced = sorted((set(_listed_outputs(self.folder / self.marker)) | set(self._names)) - {self.marker})
        check_not_inputs([self.folder / n for n in replaced], self.inputs)
        _swap(self.folder, self.staging, self._names, replaced, self.marker)
        self._committed = True

    def _close(self) -> None:
        try:
            if self.staging is not None:
                shutil.rmtree(self.staging, ignore_errors=True)
                self.staging = None
            if self._created and not self._committed and self.folder.is_dir():
                leftovers = [p for p in self.folder.iterdir() if p.name != LOCK_NAME]
                if not leftovers:
                    if self._lock is not None:
                        self._lock.release()
                    self.folder.rmdir()
        finally:
            if self._lock is not None:
                self._lock.release()


def _write_synced(path: Path, text: str) -> None:
    with open(path, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems cannot sync a directory; the renames stand anyway
        pass
    finally:
        os.close(fd)


def _listed_outputs(marker: Path) -> list[str]:
    """The "outputs" a result's marker (summary.json) lists: the files of the previous result."""
    try:
        names = json.loads(marker.read_text()).get("outputs", [])
    except (OSError, ValueError, AttributeError):
        return []
    return [n for n in names if isinstance(n, str) and Path(n).name == n and not n.startswith(".")]


def _swap(folder: Path, staging: Path, names: list[str], replaced: list[str], marker: str) -> None:
    """Move the previous result's files (`replaced`: what the new set writes or the old one
    listed) into a backup folder, marker first, then the staged files into place, marker last.
    Renames within one folder need no space; if one fails all are undone and OutputError raised."""
    backup = folder / f"{BACKUP_PREFIX}{os.getpid()}-{secrets.token_hex(4)}"
    moved_out: list[str] = []
    moved_in: list[str] = []
    try:
        backup.mkdir()
        for name in (marker, *replaced):
            if (folder / name).exists() or (folder / name).is_symlink():
                os.rename(folder / name, backup / name)
                moved_out.append(name)
        for name in (*names, marker):
            os.rename(staging / name, folder / name)
            moved_in.append(name)
    except BaseException as e:
        for name in reversed(moved_in):
            try:
                os.rename(folder / name, staging / name)
            except OSError:
                pass
        for name in [n for n in moved_out if n != marker] + [n for n in moved_out if n == marker]:
            try:
                os.rename(backup / name, folder / name)
            except OSError:
                pass
        shutil.rmtree(backup, ignore_errors=True)
        if isinstance(e, OSError):
            raise output_error(e) from None
        raise
    _fsync_dir(folder)
    shutil.rmtree(backup, ignore_errors=True)


def recover(folder: str | os.PathLike, marker: str = "summary.json") -> list[str]:
    """Clean up after runs into `folder` that were killed (call it holding the folder's lock):
    a commit cut off before its marker landed is undone (the previous result restored), staging
    folders are removed, and so are temporary files of processes no longer running. Returns a
    note per thing done."""
    folder = Path(folder)
    notes = []
    for backup in sorted(folder.glob(f"{BACKUP_PREFIX}*")):
        files = sorted(p.name for p in backup.iterdir())
        if files and not (folder / marker).exists():
            for name in sorted(files, key=lambda n: n == marker):  # the marker last
                if (folder / name).exists():
                    os.unlink(folder / name)  # a file of the new set, which never got its marker
                os.rename(backup / name, folder / name)
            notes.append(f"{folder}: restored the previous result, whose replacement was cut off "
                         f"(run {_pid_of(backup.name, BACKUP_PREFIX)})")
        shutil.rmtree(backup, ignore_errors=True)
    for staging in sorted(folder.glob(f"{STAGING_PREFIX}*")):
        n = sum(1 for p in staging.rglob("*") if p.is_file())
        shutil.rmtree(staging, ignore_errors=True)
        notes.append(f"{folder}: removed {staging.name}, the {n} unfinished file(s) of a run that was stopped "
                     f"(pid {_pid_of(staging.name, STAGING_PREFIX)})")
    for p in sorted(folder.iterdir()):
        m = _TEMPORARY.match(p.name)
        if m and p.is_file() and not pid_alive(int(m.group(1))):
            p.unlink()
            notes.append(f"{p}: removed, a temporary file of a run that was stopped (pid {m.group(1)})")
    return notes


def _pid_of(name: str, prefix: str) -> str:
    return name[len(prefix):].split("-")[0]
