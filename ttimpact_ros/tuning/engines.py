"""Where fitness evaluations run: local processes (default) or a Ray cluster.

Both engines are deterministic maps (results in input order), so a tuning run gives the same
result for the same seed on either. On these development machines every Ray process stays on
loopback and offline: node IP 127.0.0.1, no dashboard, usage statistics off
(``RAY_USAGE_STATS_ENABLED=0``, also in ``config/loopback.env``).
"""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Callable, Iterable, Protocol, Sequence


class Engine(Protocol):
    workers: int

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]: ...

    def close(self) -> None: ...


class LocalEngine:
    """Evaluate in this process (``workers=1``) or a pool of ``workers`` local processes."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = int(workers)
        self._pool: ProcessPoolExecutor | None = None

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        if self.workers == 1:
            return [fn(it) for it in items]
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers)
        return list(self._pool.map(fn, items))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class RayEngine:
    """Evaluate as Ray tasks (``pip install .[cluster]``).

    ``address=None`` starts a private local Ray instance bound to 127.0.0.1 with ``workers``
    CPUs; an address (``ray://host:10001`` or ``host:6379``) joins an existing cluster.
    """

    name = "ray"

    def __init__(self, workers: int = 1, address: str | None = None) -> None:
        os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
        if not address:
            # A private instance is a single-node "local" Ray: with clustering disabled Ray
            # resolves the node IP to the loopback address instead of the first interface
            # (read by ray._private.ray_constants at import, hence before importing ray).
            os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
        try:
            import ray  # lazy: optional dependency (ray, the 'cluster' extra)
        except ImportError:
            raise ValueError("the Ray engine needs Ray: pip install '.[cluster]'") from None
        self._ray = ray
        self.workers = int(workers)
        self._owns = not ray.is_initialized()
        if self._owns:
            kwargs: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False,
                                          configure_logging=False)
            if address:
                ray.init(address=address, **kwargs)
            else:
                ray.init(num_cpus=self.workers, **kwargs)
        self._remote = ray.remote(_call)

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        fn_ref = self._ray.put(fn)
        return self._ray.get([self._remote.remote(fn_ref, it) for it in items])

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()


def _call(fn: Callable[[Any], Any], item: Any) -> Any:
    return fn(item)


def make_engine(name: str, workers: int = 1, address: str | None = None) -> Engine:
    if name == "local":
        if address:
            raise ValueError("--address is only meaningful with --engine ray")
        return LocalEngine(workers)
    if name == "ray":
        return RayEngine(workers, address)
    raise ValueError(f"unknown engine {name!r}: choose 'local' or 'ray'")


def available_engines() -> Iterable[str]:
    yield "local"
    try:
        import ray  # lazy: optional dependency, probed only  # noqa: F401
        yield "ray"
    except ImportError:
        pass
