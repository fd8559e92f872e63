"""Several processes, one computation: JAX's multi-process runtime for maps and design sweeps.

Every process runs the same program. After :func:`initialize`, ``jax.devices()`` lists the devices
of every process (one global mesh), and the sharded builders split their work over it:
``build_map(hand, ..., devices=jax.devices())`` gives each device a contiguous block of the
candidate chunks and merges the per-voxel selection across all of them, and
``sweep_designs(..., devices=jax.devices())`` splits the designs; every process receives the whole,
replicated result (the same :class:`~ftm_jax.maps.ftm_map.FtmMap` a single process makes). Which
process writes files is the caller's choice; the CLI writes from process 0 only.

A cluster is described by three values, given as arguments or environment variables:

=====================  ==========================  =============================================
value                  environment variable        meaning
=====================  ==========================  =============================================
coordinator            ``FTM_JAX_COORDINATOR``     ``HOST:PORT`` of process 0 (every process
                                                   gives the same), or ``auto`` for JAX's own
                                                   detection (SLURM, Open MPI, ...)
num_processes          ``FTM_JAX_NUM_PROCESSES``   how many processes take part
process_id             ``FTM_JAX_PROCESS_ID``      this process's index, 0 .. num_processes - 1
timeout                ``FTM_JAX_TIMEOUT``         seconds (default 60): a process that has not
                                                   joined by then, or has stopped answering for
                                                   that long, ends the computation with an error
=====================  ==========================  =============================================

Faults: a process that never joins makes :func:`initialize` raise an FtmError on the others after
``timeout`` s. A process that dies later is noticed by JAX's coordination service within
``timeout`` s (its heartbeat stops); the runtime then ends every other process (status 134,
JAX's message on stderr): never a hang. ``ftm-jax map --processes N`` (:mod:`ftm_jax.cli.launch`)
watches its N processes and stops the others as soon as one fails.

On CPUs the processes exchange the selection with Gloo (``jax_cpu_collectives_implementation``).

References:
  JAX documentation, "Distributed arrays and automatic parallelization" and "Multi-process
  environments" (``jax.distributed.initialize``).
"""

from __future__ import annotations

import os
from typing import Mapping, NamedTuple

import jax

from ftm_jax.errors import FtmError

ENV_COORDINATOR = "FTM_JAX_COORDINATOR"
ENV_NUM_PROCESSES = "FTM_JAX_NUM_PROCESSES"
ENV_PROCESS_ID = "FTM_JAX_PROCESS_ID"
ENV_TIMEOUT = "FTM_JAX_TIMEOUT"
#: Seconds a process may take to join, or stay silent, before the others stop with an error.
DEFAULT_TIMEOUT = 60


class Cluster(NamedTuple):
  """Where this process stands in a multi-process run.

  Attributes:
    coordinator: ``HOST:PORT`` of process 0's coordination service, or ``"auto"``.
    num_processes: number of processes (None with ``"auto"``: detected).
    process_id: this process's index (None with ``"auto"``: detected).
    timeout: join and heartbeat timeout in seconds.
  """
  coordinator: str
  num_processes: int | None
  process_id: int | None
  timeout: int = DEFAULT_TIMEOUT


def _int(value, name: str, lo: int, source: str) -> int:
  try:
    v = int(str(value).strip())
  except ValueError:
    raise FtmError(f"expected an integer, got {value!r}", source=source, field=name) from None
  if v < lo:
    raise FtmError(f"expected an integer >= {lo}, got {v}", source=source, field=name)
  return v


def cluster(coordinator: str | None = None, num_processes=None, process_id=None, timeout=None, *,
            environ: Mapping[str, str] | None = None) -> Cluster | None:
  """The cluster described by the arguments, else by the environment; None for a single process.

  Args:
    coordinator: ``HOST:PORT`` or ``"auto"`` (default ``$FTM_JAX_COORDINATOR``).
    num_processes: process count (default ``$FTM_JAX_NUM_PROCESSES``).
    process_id: this process's index (default ``$FTM_JAX_PROCESS_ID``).
    timeout: seconds (default ``$FTM_JAX_TIMEOUT``, else :data:`DEFAULT_TIMEOUT`).
    environ: the environment to read (default ``os.environ``).

  Returns:
    A :class:`Cluster`, or None when no coordinator is given.

  Raises:
    FtmError: naming the variable, for a malformed address, a count below 1, an id outside
      ``0 .. num_processes - 1``, or a coordinator without the count and id.
  """
  env = os.environ if environ is None else environ
  src = lambda name, given: "argument" if given is not None else "environment"
  coord = coordinator if coordinator is not None else env.get(ENV_COORDINATOR)
  if coord is None or not str(coord).strip():
    return None
  coord = str(coord).strip()
  t_raw = timeout if timeout is not None else env.get(ENV_TIMEOUT)
  t = DEFAULT_TIMEOUT if t_raw is None else _int(t_raw, ENV_TIMEOUT, 1, src(ENV_TIMEOUT, timeout))
  if coord == "auto":
    return Cluster("auto", None, None, t)
  host, sep, port = coord.rpartition(":")
  if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
    raise FtmError(f"expected HOST:PORT (e.g. 10.0.0.1:12345) or 'auto', got {coord!r}",
                   source=src(ENV_COORDINATOR, coordinator), field=ENV_COORDINATOR)
  n_raw = num_processes if num_processes is not None else env.get(ENV_NUM_PROCESSES)
  i_raw = process_id if process_id is not None else env.get(ENV_PROCESS_ID)
  for raw, name in ((n_raw, ENV_NUM_PROCESSES), (i_raw, ENV_PROCESS_ID)):
    if raw is None:
      raise FtmError(f"a coordinator ({coord}) is given, so this must be given too (as an "
                     "argument, e.g. the CLI's --num-processes / --process-id, or in the "
                     "environment)", source="environment", field=name)
  n = _int(n_raw, ENV_NUM_PROCESSES, 1, src(ENV_NUM_PROCESSES, num_processes))
  i = _int(i_raw, ENV_PROCESS_ID, 0, src(ENV_PROCESS_ID, process_id))
  if i >= n:
    raise FtmError(f"expected 0 .. {n - 1} ({ENV_NUM_PROCESSES} is {n}), got {i}",
                   source=src(ENV_PROCESS_ID, process_id), field=ENV_PROCESS_ID)
  return Cluster(coord, n, i, t)


def initialize(c: Cluster) -> None:
  """Join the multi-process run ``c`` (call once, before any JAX computation).

  Args:
    c: from :func:`cluster`.

  Raises:
    FtmError: when the coordinator cannot be reached or the other processes do not all join within
      ``c.timeout`` seconds, or JAX has already started computing in this process.
  """
  if jax.distributed.is_initialized():
    return
  jax.config.update("jax_cpu_collectives_implementation", "gloo")  # CPU devices (GPUs use NCCL)
  kw = dict(initialization_timeout=int(c.timeout), heartbeat_timeout_seconds=int(c.timeout))
  where = "auto-detected cluster" if c.coordinator == "auto" else (
      f"coordinator {c.coordinator} (process {c.process_id} of {c.num_processes})")
  try:
    if c.coordinator == "auto":
      jax.distributed.initialize(**kw)
    else:
      jax.distributed.initialize(c.coordinator, c.num_processes, c.process_id, **kw)
  except RuntimeError as e:  # XlaRuntimeError: unreachable coordinator, missing processes
    text = " ".join(str(e).split())[:400]
    if "must be called before" in text:
      raise FtmError("this process has already computed with JAX; join the multi-process run "
                     "before anything else (ftm_jax.distributed.initialize first)",
                     field=ENV_COORDINATOR) from None
    raise FtmError(f"could not join the {where} within {c.timeout} s: {text}",
                   field=ENV_COORDINATOR) from None


def is_main() -> bool:
  """Whether this is process 0 (the one that writes files), also True for a single process."""
  return jax.process_index() == 0
