"""Run a command as several processes of one JAX computation, and watch them (``--processes N`` and
the cluster options of ``ftm-jax map``).

Two ways in, one mechanism:

* ``ftm-jax map --processes N`` on one machine: N worker processes on the loopback address
  (coordinator ``127.0.0.1:<free port>``), the machine's cores split evenly between them (each
  pinned to its share with ``sched_setaffinity``).
* On a cluster, one ``ftm-jax map`` per host (or per GPU) with the coordinator, the process count
  and this process's id given by ``--coordinator/--num-processes/--process-id`` or by the
  environment (:mod:`ftm_jax.distributed`); ``--coordinator auto`` lets JAX detect SLURM and
  similar schedulers. Each starts one worker.

The command that was asked for is the supervisor: it starts its worker(s), each the same command
line with ``FTM_JAX_WORKER=1`` and the cluster in the environment, forwards process 0's output, and
watches. When a worker fails (an error, a crash, a kill, or JAX's runtime ending it because another
process died or never joined within the timeout) the supervisor stops its other workers, removes any
staging files they left in the output directory, and prints one ``error:`` line naming the process
and the reason, without JAX's stack dump; its status is then 1 (2 or 130 when process 0 stopped on
bad input or Ctrl-C, whose line it has already printed). Only process 0 writes outputs.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import NamedTuple, Sequence

from ftm_jax import distributed, files

#: Environment variable that marks a worker (set by the supervisor; a user never sets it).
ENV_WORKER = "FTM_JAX_WORKER"
#: Seconds a stopped worker gets to clean up after SIGINT before it is killed.
GRACE_SECONDS = 5.0
#: Lines of JAX's runtime dump (absl log lines, the C++ stack trace) kept out of the output.
_DUMP = re.compile(r"^([FEWI]\d{4} \d\d:\d\d:\d\d|\*\*\* Check failure|\s+@\s+0x)")
_FATAL = re.compile(r"^F\d{4} [^\]]*\] (.*)")
#: Lines of the collectives' chatter, not shown.
_NOISE = re.compile(r"^\[Gloo\]")


def is_worker(environ=None) -> bool:
  """Whether this process is a worker started by a supervisor."""
  return (os.environ if environ is None else environ).get(ENV_WORKER) == "1"


def free_port() -> int:
  """A TCP port on 127.0.0.1 that is free now (for a local coordinator)."""
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def core_shares(n: int) -> list[set[int] | None]:
  """The CPU cores each of ``n`` local processes is pinned to: this process's cores split into
  ``n`` equal contiguous shares, or no pinning (None) when there are fewer cores than processes or
  the platform cannot pin."""
  if not hasattr(os, "sched_getaffinity"):
    return [None] * n
  cores = sorted(os.sched_getaffinity(0))
  k = len(cores) // n
  if k == 0:
    return [None] * n
  return [set(cores[i * k:(i + 1) * k]) for i in range(n)]


class Worker(NamedTuple):
  """A started worker: its process, its index, the threads reading its output and what they kept."""
  index: int
  proc: subprocess.Popen
  readers: list
  tail: list
  dump: list


def _pump(stream, echo: bool, tail: list, dump: list, target=None) -> None:
  """Copy a worker's stderr (or stdout) to ``target`` (default our stderr) when ``echo``, keeping
  its last lines; JAX's runtime dump is kept in ``dump`` instead of being shown, the collectives'
  chatter is dropped."""
  target = target or sys.stderr
  buf = b""
  while True:
    chunk = os.read(stream.fileno(), 4096)
    if not chunk:
      break
    buf += chunk
    parts = re.split(rb"(?<=[\r\n])", buf)
    buf = parts.pop()  # the unfinished part (no \r or \n yet)
    for p in parts:
      text = p.decode(errors="replace")
      if _DUMP.match(text) or dump and text.strip() and not text.startswith("warning:"):
        dump.append(text.rstrip())  # everything after a fatal line belongs to the dump
        continue
      if _NOISE.match(text):
        continue
      tail.append(text.rstrip())
      del tail[:-40]
      if echo:
        target.write(text)
        target.flush()
  if buf:
    tail.append(buf.decode(errors="replace").rstrip())
    if echo:
      target.write(buf.decode(errors="replace"))
      target.flush()
  stream.close()


def _start(argv: Sequence[str], env: dict, index: int, echo: bool, cores) -> Worker:
  pre = None
  if cores is not None:
    pre = lambda: os.sched_setaffinity(0, cores)
  proc = subprocess.Popen([sys.executable, "-m", "ftm_jax.cli", *argv], env=env,
                          stdout=subprocess.PIPE if echo else subprocess.DEVNULL,
                          stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, preexec_fn=pre,
                          start_new_session=True)
  tail, dump = [], []
  readers = [threading.Thread(target=_pump, args=(proc.stderr, echo, tail, dump), daemon=True)]
  if echo:
    readers.append(threading.Thread(target=_pump, args=(proc.stdout, True, [], [], sys.stdout),
                                    daemon=True))
  for r in readers:
    r.start()
  return Worker(index, proc, readers, tail, dump)


def _stop(workers: Sequence[Worker]) -> None:
  """SIGINT to every worker still running (they undo their outputs), SIGKILL after the grace time."""
  live = [w for w in workers if w.proc.poll() is None]
  for w in live:
    try:
      os.killpg(w.proc.pid, signal.SIGINT)
    except ProcessLookupError:
      pass
  deadline = time.monotonic() + GRACE_SECONDS
  for w in live:
    try:
      w.proc.wait(max(deadline - time.monotonic(), 0.0))
    except subprocess.TimeoutExpired:
      try:
        os.killpg(w.proc.pid, signal.SIGKILL)
      except ProcessLookupError:
        pass
      w.proc.wait()


def _join(workers: Sequence[Worker]) -> None:
  for w in workers:
    for r in w.readers:
      r.join(2.0)


def reason(w: Worker, timeout: int) -> str:
  """Why a worker ended, in one line: its status or signal and the gist of its last message."""
  code = w.proc.returncode
  if code < 0:
    try:
      how = f"was killed by signal {signal.Signals(-code).name}"
    except ValueError:
      how = f"was killed by signal {-code}"
  else:
    how = f"exited with status {code}"
  fatal = next((m.group(1) for m in map(_FATAL.match, w.dump) if m), None)
  if fatal:
    text = " ".join(w.dump)
    detail = re.search(r"(Task \d+ heartbeat timeout|DEADLINE_EXCEEDED|Shutdown barrier has failed"
                       r"|RegisterTask)", text)
    if "distributed service" in fatal:
      gist = ("JAX's distributed runtime ended it: another process died, or did not join or "
              f"answer within the {timeout} s timeout")
    else:
      gist = " ".join(fatal.split(". ")[0].split())[:300]
    return f"{how}: {gist}" + (f" ({detail.group(1)})" if detail else "")
  if code < 0:  # killed from outside: what it printed before says nothing about why
    return how
  last = next((t for t in reversed(w.tail) if t.strip()), "")
  return how + (f": {' '.join(last.split())[:300]}" if last else "")


def _cleanup(out: Path | None, since: float) -> None:
  """Remove staging files and directories (``files.TEMP_PREFIX``) a stopped worker left in ``out``
  since ``since`` (nothing older: another run's are not ours to judge)."""
  if out is None or not out.is_dir():
    return
  for p in out.iterdir():
    if p.name.startswith(files.TEMP_PREFIX) and p.lstat().st_mtime >= since - 1:
      if p.is_dir() and not p.is_symlink():
        for q in sorted(p.rglob("*"), reverse=True):
          q.rmdir() if q.is_dir() and not q.is_symlink() else q.unlink()
        p.rmdir()
      else:
        p.unlink()


def supervise(argv: Sequence[str], clusters: Sequence[distributed.Cluster], *, echo: Sequence[bool],
              pin: bool, out: Path | None, label: str) -> int:
  """Start one worker per cluster description, forward output, stop the rest when one fails.

  Args:
    argv: the command line (after ``ftm-jax``) each worker runs.
    clusters: each worker's place in the run (its environment).
    echo: per worker, whether its output is shown.
    pin: pin local workers to equal shares of this process's cores.
    out: the output directory (staging files a stopped worker leaves there are removed).
    label: how the processes are named in messages (``"process"``).

  Returns:
    The exit status: 0, or that of the failure.
  """
  since = time.time()
  shares = core_shares(len(clusters)) if pin else [None] * len(clusters)
  workers = []
  try:
    for i, (c, show, cores) in enumerate(zip(clusters, echo, shares)):
      env = dict(os.environ, **{ENV_WORKER: "1", distributed.ENV_COORDINATOR: c.coordinator,
                                distributed.ENV_TIMEOUT: str(c.timeout)})
      if c.num_processes is not None:
        env[distributed.ENV_NUM_PROCESSES] = str(c.num_processes)
        env[distributed.ENV_PROCESS_ID] = str(c.process_id)
      workers.append(_start(argv, env, i, show, cores))
    failed = None
    while failed is None and any(w.proc.poll() is None for w in workers):
      failed = next((w for w in workers if w.proc.poll() not in (None, 0)), None)
      if failed is None:
        time.sleep(0.1)
    if failed is None:
      failed = next((w for w in workers if w.proc.returncode != 0), None)
  except KeyboardInterrupt:
    _stop(workers)
    _join(workers)
    _cleanup(out, since)
    print("interrupted: every process stopped" + (f"; nothing written to {out}" if out else ""),
          file=sys.stderr)
    return 130
  if failed is None:
    _join(workers)
    return 0
  _stop(workers)
  _join(workers)
  _cleanup(out, since)
  c = clusters[failed.index]
  who = f"{label} {c.process_id if c.process_id is not None else failed.index}"
  if c.num_processes is not None:
    who += f" of {c.num_processes}"
  code = failed.proc.returncode
  if echo[failed.index] and code in (2, 130):
    return code  # bad input or Ctrl-C: the worker's own line has been shown
  others = len(workers) - 1
  print(f"error: {who} {reason(failed, c.timeout)}" + (f"; stopped the other {others}" if others else "")
        + (f"; nothing written to {out}" if out else ""), file=sys.stderr, flush=True)
  return 1


def local_clusters(n: int, timeout: int) -> list[distributed.Cluster]:
  """``n`` local processes around a coordinator on 127.0.0.1 (a free port)."""
  address = f"127.0.0.1:{free_port()}"
  return [distributed.Cluster(address, n, i, timeout) for i in range(n)]
