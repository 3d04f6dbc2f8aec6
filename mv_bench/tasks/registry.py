"""The task registry: every name a task goes by, derived from its class.

A task class declares itself once, with class attributes of its ``MVEnv`` subclass:

* ``task_name``: its short name (CLI, configs, suites), e.g. ``"door"``;
* ``expert``: ``"module:Class"`` of its scripted expert, imported on first use (optional);
* ``gym_name``: the task part of its gymnasium ids ``mv_bench/<gym_name>-<view>-v0``
  (optional; default: the short name in CamelCase, ``"pick_and_insert"`` ->
  ``"PickAndInsert"``).

Defining such a class registers it (``MVEnv.__init_subclass__`` calls :func:`register`):
its short name goes into :data:`TASKS`, its expert into :data:`EXPERTS`, and every
listener given to :func:`on_register` (the gymnasium registration in
``mv_bench.tasks.gym``) hears of it, whenever it was defined. A class without
``task_name`` of its own (a shared base such as ``CabinetEnv``) is not a task.
"""
from __future__ import annotations

from typing import Callable

#: short task name -> robosuite env name (the class name), in the order of definition
TASKS: dict = {}
#: robosuite env name -> "module:Class" of its scripted expert
EXPERTS: dict = {}
_CLASSES: dict = {}
_LISTENERS: list = []


def default_gym_name(task_name: str) -> str:
    """The short name in CamelCase: ``"pick_and_insert"`` -> ``"PickAndInsert"``."""
    return "".join(part[:1].upper() + part[1:] for part in task_name.split("_"))


def gym_id(cls, view: str) -> str:
    """The gymnasium id of a task class in a view."""
    return f"mv_bench/{cls.gym_name or default_gym_name(cls.task_name)}-{view}-v0"


def register(cls) -> None:
    """Enter a task class under its declared names; a short name already taken by a class
    of another name is a ValueError. Redefining a class (same name) replaces it."""
    name = cls.task_name
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"{cls.__name__}.task_name must be a short identifier such as 'door', got {name!r}")
    if TASKS.get(name, cls.__name__) != cls.__name__:
        raise ValueError(f"task name {name!r} of {cls.__name__} is taken by {TASKS[name]}")
    TASKS[name] = cls.__name__
    _CLASSES[name] = cls
    if cls.expert:
        EXPERTS[cls.__name__] = cls.expert
    else:
        EXPERTS.pop(cls.__name__, None)
    for listener in _LISTENERS:
        listener(name, cls)


def unregister(task_name: str) -> None:
    """Remove a task from :data:`TASKS` and :data:`EXPERTS` (tests that define a task of
    their own clean up with it; ids already given to listeners stay)."""
    cls = _CLASSES.pop(task_name)
    del TASKS[task_name]
    EXPERTS.pop(cls.__name__, None)


def on_register(listener: Callable) -> None:
    """Call ``listener(task_name, cls)`` for every task registered so far and every one
    registered later."""
    _LISTENERS.append(listener)
    for name, cls in list(_CLASSES.items()):
        listener(name, cls)


__all__ = ["TASKS", "EXPERTS", "register", "unregister", "on_register", "gym_id", "default_gym_name"]
