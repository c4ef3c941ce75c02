"""Optional real-time settings of the control thread: SCHED_FIFO, CPU affinity, mlockall, GC.

Each setting that cannot be applied yields a clear warning and the daemon goes on: a
development machine without CAP_SYS_NICE must still run the loop, only with more jitter.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
from dataclasses import dataclass, field
from typing import Literal

GcMode = Literal["normal", "freeze", "disable"]

_MCL_CURRENT = 1
_MCL_FUTURE = 2


@dataclass(frozen=True, slots=True)
class RealtimeSettings:
    """What to ask of the operating system; the defaults ask nothing."""

    fifo_priority: int | None = None  # 1..99, SCHED_FIFO
    cpu_affinity: tuple[int, ...] = ()  # CPUs the daemon may run on
    lock_memory: bool = False  # mlockall(MCL_CURRENT | MCL_FUTURE)
    gc_mode: GcMode = "normal"
    """"freeze": gc.freeze(), and the collector runs only where the loop calls collect_if_due
    (between cycles); "disable": no collection at all."""


@dataclass(slots=True)
class AppliedRealtime:
    """What was applied, and a warning for each setting that was not."""

    applied: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    gc_was_enabled: bool = True
    scheduler_before: tuple[int, int] | None = None
    """The calling thread's policy and priority before SCHED_FIFO, when that was applied."""
    affinity_before: set[int] | None = None
    """The calling thread's CPUs before the CPU affinity, when that was applied."""


def has_cpu_affinity() -> bool:
    """Whether this system can pin threads to CPUs (Linux can; macOS has no sched_setaffinity)."""
    return hasattr(os, "sched_getaffinity") and hasattr(os, "sched_setaffinity")


def apply_realtime(settings: RealtimeSettings) -> AppliedRealtime:
    """Apply the settings to the calling thread/process; never raises for a refused setting."""
    result = AppliedRealtime(gc_was_enabled=gc.isenabled())
    if settings.cpu_affinity and not has_cpu_affinity():
        result.warnings.append(
            f"cannot set CPU affinity to {list(settings.cpu_affinity)}: this system has no "
            "sched_setaffinity; running on any CPU"
        )
    elif settings.cpu_affinity:
        before = os.sched_getaffinity(0)
        _set_affinity(set(settings.cpu_affinity), result)
        if os.sched_getaffinity(0) != before:
            result.affinity_before = before
    if settings.fifo_priority is not None:
        try:
            policy = os.sched_getscheduler(0)
            priority = os.sched_getparam(0).sched_priority
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(settings.fifo_priority))
            result.scheduler_before = (policy, priority)
            result.applied.append(f"SCHED_FIFO priority {settings.fifo_priority}")
        except (OSError, AttributeError) as exc:
            result.warnings.append(
                f"cannot switch to SCHED_FIFO priority {settings.fifo_priority}: {exc} "
                "(needs CAP_SYS_NICE or a LimitRTPRIO); running with the default scheduler"
            )
    if settings.lock_memory:
        error = _mlockall()
        if error is None:
            result.applied.append("mlockall")
        else:
            result.warnings.append(
                f"cannot lock memory (mlockall): {error} (needs CAP_IPC_LOCK or a large "
                "LimitMEMLOCK); page faults may add latency"
            )
    if settings.gc_mode == "freeze":
        gc.collect()
        gc.freeze()
        gc.disable()  # collect_if_due does what it would, at a point the loop chooses
        result.applied.append("gc frozen, collected between cycles")
    elif settings.gc_mode == "disable":
        gc.collect()
        gc.freeze()
        gc.disable()
        result.applied.append("gc disabled")
    return result


def _set_affinity(wanted: set[int], result: AppliedRealtime) -> None:
    """Pin the process to `wanted`; a CPU this machine does not have (or that the daemon may not
    use) is a warning naming it, whether none of the CPUs is there (the kernel refuses) or only
    some (the kernel takes the others without a word)."""
    allowed = sorted(os.sched_getaffinity(0))
    missing = sorted(cpu for cpu in wanted if cpu not in allowed)
    if len(missing) == len(wanted):
        result.warnings.append(
            f"cannot set CPU affinity to {sorted(wanted)}: no such CPU here (the daemon may "
            f"run on CPUs {allowed}); running on any of those"
        )
        return
    try:
        os.sched_setaffinity(0, wanted.difference(missing))
    except OSError as exc:
        result.warnings.append(
            f"cannot set CPU affinity to {sorted(wanted)}: {exc}; running on any CPU"
        )
        return
    running = sorted(os.sched_getaffinity(0))
    if missing:
        result.warnings.append(
            f"CPU affinity {sorted(wanted)}: no CPU {', '.join(map(str, missing))} here (the "
            f"daemon may run on CPUs {allowed}); running on {running}"
        )
    result.applied.append(f"cpu_affinity={running}")


def collect_if_due() -> int:
    """The collection the garbage collector would start at its next allocation, now.

    With automatic collection off (gc mode "freeze") the loop calls this after its TORQUE
    has gone: a collection of the young objects (tens of microseconds) then never lands
    between a SYNC and its TORQUE. When and which generation are the interpreter's rule:
    once the allocations pass the first threshold, the oldest generation whose count passes
    its threshold, else the youngest. The interpreter also puts the oldest off until a
    quarter of its objects are new, which Python cannot see: here a full collection may come
    sooner, never later. Returns the objects collected (0 when none was due)."""
    young, middle, old = gc.get_count()
    first, second, third = gc.get_threshold()
    if first == 0 or young <= first:
        return 0
    generation = 2 if old > third else (1 if middle > second else 0)
    return gc.collect(generation)


def restore_realtime(applied: AppliedRealtime) -> list[str]:
    """Undo what `apply_realtime` did to the calling thread once the loop is over, memory locks
    aside: the GC settings, and the scheduling policy and CPUs. The thread may go on (a
    process that runs the loop again, or the demo's next controller), and what it starts
    inherits them: an emulator's thread or a log writer left at SCHED_FIFO on the loop's CPU
    would take it from the next loop. Returns a warning for each that could not be undone
    (a higher priority than the loop's, without the right to set it again; a CPU set that
    shrank meanwhile)."""
    restore_gc(applied)
    warnings = []
    if applied.scheduler_before is not None:
        policy, priority = applied.scheduler_before
        try:
            os.sched_setscheduler(0, policy, os.sched_param(priority))
        except OSError as exc:
            warnings.append(
                f"cannot give the loop's thread back its scheduling policy {policy} priority "
                f"{priority}: {exc}; it stays at SCHED_FIFO"
            )
    if applied.affinity_before is not None:
        try:
            os.sched_setaffinity(0, applied.affinity_before)
        except OSError as exc:
            warnings.append(
                f"cannot give the loop's thread back its CPUs {sorted(applied.affinity_before)}: "
                f"{exc}; it stays on {sorted(os.sched_getaffinity(0))}"
            )
    return warnings


def restore_gc(applied: AppliedRealtime) -> None:
    """Undo the GC settings once the loop is over (the process may log or analyse afterwards)."""
    gc.unfreeze()
    if applied.gc_was_enabled:
        gc.enable()


def _mlockall() -> str | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return "no C library found"
    libc = ctypes.CDLL(name, use_errno=True)
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        return os.strerror(ctypes.get_errno())
    return None
