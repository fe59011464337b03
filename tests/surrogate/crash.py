"""Run a ``railtwin`` command in this process and SIGKILL it at a chosen moment.

Used by tests/surrogate/test_reliability_crash.py::

    python -m tests.surrogate.crash [--physics analytic|slow] [--kill SPEC] -- ARGS...

``ARGS`` are the ``railtwin`` arguments. ``SPEC`` says when the process kills itself (SIGKILL,
as ``kill -9`` would, so nothing is flushed or cleaned up):

- ``replace:GLOB:N``: just before the N-th ``os.replace`` onto a file whose name matches GLOB;
- ``replaced:GLOB:N``: just after it;
- ``rename:GLOB:N``: just before the N-th ``os.rename`` of a path whose name matches GLOB;
- ``fsync:GLOB:N``: just before the N-th ``os.fsync`` of a file whose name matches GLOB;
- ``step:N``: at the N-th optimiser step of training (mid-training).

``--physics analytic`` makes ``generate`` and ``retrain`` run the analytic stand-in physics
(tests/surrogate/analytic.py) instead of ``physics.tgamma``; ``slow`` the same, sleeping
``RAILTWIN_CRASH_SLEEP`` seconds per chunk and writing a marker ``PID.FIRST_ID`` into the folder
``RAILTWIN_CRASH_MARKERS`` when a chunk starts (so a test knows a worker is busy).
"""

from __future__ import annotations

import fnmatch
import os
import signal
import sys
import time


def _die():
    os.kill(os.getpid(), signal.SIGKILL)


def slow_analytic(conditions):
    """The analytic physics, slowly, leaving a marker per chunk (picklable for loky)."""
    from tests.surrogate.analytic import analytic_tgamma

    markers = os.environ.get("RAILTWIN_CRASH_MARKERS")
    if markers:
        first = f"{conditions['speed_m_s'].iloc[0]:.6f}"
        with open(os.path.join(markers, f"{os.getpid()}.{first}"), "w") as fh:
            fh.write(str(os.getppid()))
    time.sleep(float(os.environ.get("RAILTWIN_CRASH_SLEEP", "0.5")))
    return analytic_tgamma(conditions)


def _counter(glob: str, n: int):
    seen = [0]

    def hit(*paths) -> bool:
        if not any(fnmatch.fnmatch(os.path.basename(os.fsdecode(p)), glob) for p in paths):
            return False
        seen[0] += 1
        return seen[0] == n

    return hit


def arm(spec: str) -> None:
    """Install the kill described by ``spec`` (see the module docstring)."""
    kind, *rest = spec.split(":")
    if kind == "step":
        import torch

        hit_step = _counter("*", int(rest[0]))
        original_step = torch.optim.AdamW.step

        def step(self, *args, **kwargs):
            if hit_step("x"):
                _die()
            return original_step(self, *args, **kwargs)

        torch.optim.AdamW.step = step
        return
    glob, n = rest[0], int(rest[1])
    hit = _counter(glob, n)
    if kind in ("replace", "replaced"):
        original_replace = os.replace

        def replace(src, dst, *args, **kwargs):
            if kind == "replace" and hit(dst):
                _die()
            original_replace(src, dst, *args, **kwargs)
            if kind == "replaced" and hit(dst):
                _die()

        os.replace = replace
    elif kind == "rename":
        original_rename = os.rename

        def rename(src, dst, *args, **kwargs):
            if hit(src):
                _die()
            original_rename(src, dst, *args, **kwargs)

        os.rename = rename
    elif kind == "fsync":
        original_fsync = os.fsync

        def fsync(fd):
            if hit(os.readlink(f"/proc/self/fd/{fd}")):
                _die()
            original_fsync(fd)

        os.fsync = fsync
    else:
        raise SystemExit(f"unknown kill spec {spec!r}")


def use_physics(name: str) -> None:
    """Make ``railtwin generate`` run a stand-in physics (its version is that callable's)."""
    import surrogate.generate as gen
    from tests.surrogate import crash
    from tests.surrogate.analytic import analytic_tgamma

    fn = {"analytic": analytic_tgamma, "slow": crash.slow_analytic}[name]
    import surrogate.retrain as rt

    rt._default_physics = lambda: fn  # what `railtwin retrain` labels new points with
    original = gen.generate

    def generate(*args, **kwargs):  # what `railtwin generate` calls, with this physics
        kwargs.setdefault("physics", fn)
        return original(*args, **kwargs)

    gen.generate = generate


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    split = argv.index("--")
    options, args = argv[:split], argv[split + 1:]
    while options:
        flag, value = options.pop(0), options.pop(0)
        if flag == "--physics":
            use_physics(value)
        elif flag == "--kill":
            arm(value)
        else:
            raise SystemExit(f"unknown option {flag}")
    from surrogate.cli import main as railtwin

    return railtwin(args)


if __name__ == "__main__":
    sys.exit(main())
