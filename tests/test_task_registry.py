"""The task registry: every task class's declared names (``task_name``, ``expert``,
``gym_name``) are what TASKS, EXPERTS and the gymnasium ids hold, and a task class defined
anywhere, here in a test, registers itself."""
import sys

import gymnasium
import pytest

import mv_bench.tasks
import mv_bench.tasks.gym  # noqa: F401  (registers the gymnasium ids)
from mv_bench.experts import EXPERTS, NoExpertError, expert_class
from mv_bench.tasks import TASKS, VIEWS, MVEnv, make_env, registry, task_class
from mv_bench.tasks.lift import MVLift

from task_helpers import forget_task


def declared_task_classes():
    """Every MVEnv subclass (at any depth) that declares a ``task_name`` of its own and is
    still its module's attribute of that name (classes that tests define in a function,
    and forget, are left out)."""
    found, todo = [], [MVEnv]
    while todo:
        cls = todo.pop()
        todo.extend(cls.__subclasses__())
        module = sys.modules.get(cls.__module__)
        if cls is not MVEnv and "task_name" in cls.__dict__ and getattr(module, cls.__name__, None) is cls:
            found.append(cls)
    return found


def package_task_modules():
    """The task modules that ``mv_bench/tasks/__init__.py`` imports, in its order."""
    with open(mv_bench.tasks.__file__, encoding="utf-8") as f:
        lines = [line.split() for line in f if line.startswith("from mv_bench.tasks.")]
    return [words[1] for words in lines if words[2] == "import" and words[1] not in (
        "mv_bench.tasks.base", "mv_bench.tasks.registry")]


def test_every_declared_task_class_is_in_tasks_experts_and_gym():
    classes = {cls.task_name: cls for cls in declared_task_classes()}
    assert set(classes) == set(TASKS)
    # TASKS lists the package's tasks in the order of its imports
    modules = package_task_modules()
    assert len(modules) == len(TASKS)
    assert [TASKS[name] for name in TASKS] == [classes[name].__name__ for name in TASKS]
    assert [classes[name].__module__ for name in TASKS] == modules
    for name, cls in classes.items():
        assert TASKS[name] == cls.__name__ and task_class(name) is cls
        module, attr = EXPERTS[cls.__name__].split(":")
        assert EXPERTS[cls.__name__] == cls.expert
        assert (expert_class(name).__module__, expert_class(name).__name__) == (module, attr)
        for view in VIEWS:
            spec = gymnasium.registry[registry.gym_id(cls, view)]
            assert spec.kwargs == {"task": name, "view": view}
    ids = {k for k in gymnasium.registry if k.startswith("mv_bench/")}
    assert ids == {registry.gym_id(cls, v) for cls in classes.values() for v in VIEWS}
    assert "mv_bench/PickAndInsert-fixed-v0" in ids  # the default gym name: CamelCase


def test_shared_bases_are_not_tasks():
    assert "CabinetEnv" not in TASKS.values() and MVEnv.__name__ not in TASKS.values()


def test_default_gym_name_is_the_short_name_in_camel_case():
    assert registry.default_gym_name("pick_and_insert") == "PickAndInsert"
    assert registry.default_gym_name("door") == "Door"


@pytest.fixture
def cleanup():
    names = []
    yield names
    for task_name, cls_name in names:
        forget_task(task_name, cls_name)


def test_a_task_class_defined_in_a_test_registers_itself(cleanup):
    cleanup.append(("toy_lift", "MVToyLift"))

    class MVToyLift(MVLift):
        task_name = "toy_lift"
        expert = "mv_bench.experts.lift:LiftExpert"
        default_horizon = 7

    assert TASKS["toy_lift"] == "MVToyLift" and EXPERTS["MVToyLift"] == MVToyLift.expert
    assert expert_class("toy_lift").__name__ == "LiftExpert"
    assert gymnasium.registry["mv_bench/ToyLift-multiview-v0"].kwargs == {"task": "toy_lift", "view": "multiview"}
    env = make_env("toy_lift", view="fixed", has_offscreen_renderer=False)
    assert type(env) is MVToyLift and env.horizon == 7
    env.close()


def test_a_task_without_an_expert_and_with_its_own_gym_name(cleanup):
    cleanup.append(("toy_bare", "MVToyBare"))

    class MVToyBare(MVLift):
        task_name = "toy_bare"
        expert = None
        gym_name = "Bare"

    assert "MVToyBare" not in EXPERTS
    with pytest.raises(NoExpertError, match="no scripted expert for MVToyBare"):
        expert_class("toy_bare")
    assert "mv_bench/Bare-fixed-v0" in gymnasium.registry


def test_a_short_name_taken_by_another_class_is_refused(cleanup):
    cleanup.append(("lift_clash_never", "MVLiftClash"))
    with pytest.raises(ValueError, match="task name 'lift' of MVLiftClash is taken by MVLift"):
        class MVLiftClash(MVLift):
            task_name = "lift"
    assert TASKS["lift"] == "MVLift"
