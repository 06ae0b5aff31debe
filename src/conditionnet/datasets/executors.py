"""Where per-episode work runs: this machine's processes, or Ray tasks on a local Ray or a cluster.

The simulator's generator and the feature cache both hand their per-episode (per-video) work to Ray the same
way: `ray_session(address)` connects (or starts a local Ray), and `map_on_actors` runs the items on long-lived
actors (each holds what is costly to build: a scene, an encoder) and yields results as tasks finish, so the
caller keeps its progress bar. Ray is optional: it is imported only
here, inside functions, and its absence is a `RayUnavailableError` that names the extra to install.

On a cluster every node must see the dataset folder at the same path (a shared file system) and run the same
conditionnet; `check_visible` makes a task stop with a clear message when its node does not.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Generator, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

#: `pool`: processes of this machine (or this process); `ray`: Ray tasks
EXECUTORS = ("pool", "ray")
INSTALL_HINT = "pip install 'conditionnet[ray]'"
# How long an interrupted map waits for the tasks of its killed actors to end before it cleans up after them;
# generous, since on a loaded machine a killed worker can take tens of seconds to be reaped
ABANDON_WAIT_S = 120

log = logging.getLogger(__name__)


class RayUnavailableError(RuntimeError):
    """Ray is not installed, or the cluster cannot be reached; the message says what to do."""


def import_ray():
    try:
        import ray
    except ImportError:
        raise RayUnavailableError(
            f"--executor ray needs the ray package, which is not installed; install it with `{INSTALL_HINT}` "
            "(or use --executor pool)"
        ) from None
    return ray


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """The `ray` module, connected: to `address` (a cluster, `auto`, or `ray://host:port`), to the Ray this
    process already joined, or to a new local Ray with `num_cpus` CPUs (default: all) on loopback.

    A Ray started here is shut down on exit; one that was already running is left as it was.
    """
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
        if address:
            options["address"] = address
        else:
            options.update(num_cpus=num_cpus, _node_ip_address="127.0.0.1")
        try:
            ray.init(**options)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = f"the Ray cluster at {address}" if address else "a local Ray"
            raise RayUnavailableError(
                f"could not start or join {where}: {exc}; check the address (`ray status` on the head node) "
                "or drop --address to run a local Ray"
            ) from None
        started = True
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def map_on_actors(
    ray, actors: list, method: str, items: Iterable[tuple], on_abandon: Callable[[tuple], None] | None = None
) -> Generator[tuple[tuple, Any], None, None]:
    """Run `actor.<method>(*item)` for every item, one item per actor at a time (the next goes to whichever
    actor is free); yield (item, result) as they finish, the result being the exception when the task failed.

    An actor that died is dropped (its item yields the error); when none is left the remaining items yield a
    RayUnavailableError. The actors are killed when the generator ends; leaving early (an interrupt, or the
    caller stopping) kills them mid-task, since `ray.cancel` does not stop a running actor task, and then
    calls `on_abandon(item)` for each item that was running, once its task has ended, so the caller can remove
    its partial output (an item whose task is still running after ABANDON_WAIT_S is left as it is and logged).
    """
    from ray.exceptions import RayActorError

    todo = list(items)[::-1]
    free = list(actors)
    running: dict[Any, tuple[Any, tuple]] = {}
    try:
        while todo or running:
            while free and todo:
                actor, item = free.pop(), todo.pop()
                running[getattr(actor, method).remote(*item)] = (actor, item)
            if not running:  # every actor died
                for item in todo[::-1]:
                    yield item, RayUnavailableError("no Ray worker left (all died); re-run to resume")
                return
            (ref,), _ = ray.wait(list(running), num_returns=1)
            actor, item = running.pop(ref)
            try:
                result = ray.get(ref)
                free.append(actor)
            except RayActorError as exc:
                result = exc
            except Exception as exc:  # the task raised: report it, the actor goes on
                result = exc
                free.append(actor)
            yield item, result
    finally:
        for actor in actors:
            try:
                ray.kill(actor)
            except Exception:  # already dead
                pass
        ended: list = []
        if running:
            # ray.kill only asks: wait until the killed tasks have failed, so no actor is still writing files
            # when on_abandon cleans up after them (or when the caller resumes the same work)
            ended, _ = ray.wait(list(running), num_returns=len(running), timeout=ABANDON_WAIT_S)
        for ref, (_, item) in running.items():
            if ref not in ended:  # cleaning up beside a live writer could leave a half-deleted item behind
                log.warning(
                    "a Ray task for %s had not stopped %d s after its actor was killed; left as it is",
                    item,
                    ABANDON_WAIT_S,
                )
            elif on_abandon is not None:
                on_abandon(item)


def check_visible(path: Path, what: str) -> None:
    """Raise when this node cannot see `path` (a cluster without the shared file system the docs require)."""
    if not Path(path).exists():
        raise RayUnavailableError(
            f"{path} ({what}) is not visible on Ray node {os.uname().nodename}: every node must mount the dataset "
            "folder at the same path (docs/scaling.md)"
        )


__all__ = [
    "EXECUTORS",
    "INSTALL_HINT",
    "RayUnavailableError",
    "map_on_actors",
    "check_visible",
    "import_ray",
    "ray_session",
]
