"""Independent pieces of work, run in this process or spread over Ray tasks, results in order.

``Workers(count, address)`` is where ``orbit-env evaluate --workers N [--ray-address ADDR]``
flies its episodes: with ``count == 1`` and no address, serially here (Ray is not imported);
otherwise one Ray task per item, on a local Ray instance of ``count`` CPUs started for the
block, or on the running cluster at ``address`` (or ``RAY_ADDRESS``). ``map`` returns exactly
what the serial loop returns, in the same order, whatever order the tasks finish in: each item
is a pure function of its arguments (seeds included), so the numbers are bit for bit the same.

Ray is the optional ``scale`` extra (``pip install -e ".[scale]"``, pinned to :data:`RAY_VERSION`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from typing import Any

#: The Ray release the ``scale`` extra pins (pyproject.toml); a cluster must run the same one.
RAY_VERSION = "2.60.0"


class ParallelError(ValueError):
    """A worker count or cluster address that cannot be used, or Ray missing; the message says what to do."""


def import_ray():
    """``ray``, or :class:`ParallelError` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ParallelError(f"parallel runs need Ray: pip install -e \".[scale]\" (ray[tune]=={RAY_VERSION}), "
                            "or run without --workers / --ray-address / --seeds") from None
    return ray


def check_worker_count(count: Any, name: str = "workers") -> int:
    """``count`` as an int >= 1, or :class:`ParallelError` naming ``name``."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ParallelError(f"{name} must be a whole number >= 1, got {count!r}")
    return count


class RaySession:
    """Ray initialized for a ``with`` block, shut down after it if the block started it.

    Attached to ``address`` when one is given (or ``RAY_ADDRESS`` is set), else a local instance
    with ``num_cpus`` CPUs (all of this machine's when None). An already initialized Ray (a
    caller's own ``ray.init``) is used as it is and left running.
    """

    def __init__(self, num_cpus: int | None = None, address: str | None = None):
        self.num_cpus = None if num_cpus is None else check_worker_count(num_cpus, "num_cpus")
        if address is not None and (not isinstance(address, str) or not address.strip()):
            raise ParallelError(f"ray_address must be a cluster address such as 'auto' or '10.0.0.1:6379', "
                                f"got {address!r}")
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        self._started = False

    def __enter__(self):
        ray = import_ray()
        if not ray.is_initialized():
            # Workers' output stays in their logs (a sweep's trials write their own): their errors reach
            # the caller as exceptions, and Ray's shutdown noise does not reach the terminal.
            options = {"include_dashboard": False, "configure_logging": True, "logging_level": "WARNING",
                       "log_to_driver": False}
            try:
                if self.address:
                    ray.init(address=self.address, **options)
                else:
                    ray.init(num_cpus=self.num_cpus, **options)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = f"the Ray cluster at {self.address!r}" if self.address else "a local Ray instance"
                raise ParallelError(f"cannot start or reach {where}: {exc}") from exc
            self._started = True
        return ray

    def __exit__(self, *exc_info) -> None:
        if self._started:
            import ray

            ray.shutdown()
            self._started = False


class Workers:
    """Where independent items run: serially here, or as Ray tasks (see the module docstring).

    Use it as a context manager around every ``map`` of one command, so one Ray instance serves
    them all; ``map`` outside a ``with`` block starts (and stops) Ray for that call alone.
    """

    def __init__(self, count: int = 1, address: str | None = None, *, from_environment: bool = True):
        self.count = check_worker_count(count)
        # RAY_ADDRESS set means "use that cluster", as for ray.init itself (unless told not to look).
        self.address = address or (os.environ.get("RAY_ADDRESS") if from_environment else None) or None
        self._session: RaySession | None = None
        if self.parallel:
            import_ray()  # say now, before any work, when Ray is missing

    @property
    def parallel(self) -> bool:
        return self.count > 1 or bool(self.address)

    @property
    def capacity(self) -> int:
        """How many tasks can run at once: ``count`` locally, the cluster's CPUs when attached."""
        if self.address and self._session is not None:
            ray = import_ray()
            return max(self.count, int(ray.cluster_resources().get("CPU", self.count)))
        return self.count

    def __enter__(self) -> "Workers":
        if self.parallel:
            self._session = RaySession(self.count, self.address)
            self._session.__enter__()
        return self

    def __exit__(self, *exc_info) -> None:
        if self._session is not None:
            self._session.__exit__(*exc_info)
            self._session = None

    def map(self, function: Callable, items: Iterable, on_result: Callable[[int, Any], None] | None = None) -> list:
        """``[function(item) for item in items]``; ``on_result(index, result)`` as each finishes.

        In parallel, ``function`` must be importable by the workers (a module-level function of
        an installed package) and its exceptions are raised here as their own type.
        """
        items = list(items)
        if not self.parallel:
            results = []
            for index, item in enumerate(items):
                results.append(function(item))
                if on_result is not None:
                    on_result(index, results[-1])
            return results
        if self._session is None:
            with self:
                return self.map(function, items, on_result)
        ray = import_ray()
        task = ray.remote(num_cpus=1, max_retries=0)(function)
        pending = {task.remote(item): index for index, item in enumerate(items)}
        results: list = [None] * len(items)
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                index = pending.pop(ref)
                try:
                    results[index] = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    raise exc.as_instanceof_cause() from None
                except ray.exceptions.RayError as exc:  # a worker that died (killed, out of memory)
                    raise ParallelError(f"a Ray worker failed on item {index}: {type(exc).__name__}: {exc}") from None
                if on_result is not None:
                    on_result(index, results[index])
        return results


#: Work in this process, one item after another (whatever RAY_ADDRESS says).
SERIAL = Workers(1, from_environment=False)
