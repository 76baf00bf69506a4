"""A skill library: several taught motions (one model each) for one generator, without ROS.

A skill is named by the ``skill`` entry of its model's training report, else by the model
file's stem. All skills of a library must run on the same interface: the same frame, space and
(in joint space) the same joints; duplicate names are refused.

Switching (:func:`switch_plan`) keeps the guarantee: every command comes from exactly one
model's certified field, started from a state inside that model's Omega (its certificate holds
from every start there); the switch is never a blend of two fields:

* **at rest** (``waiting``, or at the goal): the new skill takes over and starts, like a fresh
  start, at the next pose inside its Omega;
* **through a stop** while moving: the stop command goes out first, then as at rest;
* **stopped**: the stop stays latched across the switch (``~/reset`` releases it, with the new
  skill's checks).
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from stable_vf_ros.runtime.config import GeneratorConfigError
from stable_vf_ros.runtime.state_machine import GeneratorState
from stable_vf_ros.runtime.supervisor import GeneratorLogic


class SkillLibraryError(GeneratorConfigError):
    """The library cannot be built (the message names the file or skill)."""


def library_files(model_path: str, model_paths: Sequence[str]) -> list[pathlib.Path]:
    """Return the model files of the library.

    ``model_paths`` (directories expand to their ``*.json``, sorted), else ``model_path``.

    Raises
    ------
    SkillLibraryError
        No file at all, a missing entry, or a directory without model files.
    """
    if not model_paths:
        if not model_path:
            raise SkillLibraryError('parameter model_path is empty (and model_paths too): give '
                                    'the model file, or model_paths for a skill library')
        return [pathlib.Path(model_path)]
    files: list[pathlib.Path] = []
    for entry in model_paths:
        path = pathlib.Path(entry)
        if path.is_dir():
            found = sorted(path.glob('*.json'))
            if not found:
                raise SkillLibraryError(f'model_paths: directory {path} holds no *.json model')
            files.extend(found)
        elif path.exists():
            files.append(path)
        else:
            raise SkillLibraryError(f'model_paths: {path} does not exist')
    return files


def skill_name(path: pathlib.Path, model: Any) -> str:
    """Return the skill's name: the model's ``report['skill']``, else the file's stem."""
    stored = (getattr(model, 'report', None) or {}).get('skill')
    return stored if isinstance(stored, str) and stored else path.stem


@dataclass(frozen=True)
class SkillLibrary:
    """Named models that can replace each other in one generator.

    Parameters
    ----------
    models : dict of str to model
        Skill name -> model, in the library's order.
    files : dict of str to Path
        Skill name -> its model file.

    Raises
    ------
    SkillLibraryError
        Models in different frames or spaces, or joint models with different joints.
    """

    models: dict[str, Any]
    files: dict[str, pathlib.Path]

    def __post_init__(self) -> None:
        first_name, first = next(iter(self.models.items()))
        for name, model in self.models.items():
            for what, value, expected in (
                    ('frame', model.frame_id, first.frame_id),
                    ('space', getattr(model, 'space', 'task'), getattr(first, 'space', 'task'))):
                if value != expected:
                    raise SkillLibraryError(
                        f'skill {name!r} is in {what} {value!r}, skill {first_name!r} in '
                        f'{expected!r}: one generator runs skills of one {what}')
            if getattr(model, 'space', 'task') == 'joint' and tuple(model.axes) != tuple(
                    first.axes):
                raise SkillLibraryError(f'skill {name!r} has the joints {list(model.axes)}, '
                                        f'skill {first_name!r} {list(first.axes)}')

    @classmethod
    def from_files(cls, files: Sequence[pathlib.Path], load: Any) -> SkillLibrary:
        """Load every file with ``load(path)``; refuse duplicate names (both files named)."""
        models: dict[str, Any] = {}
        sources: dict[str, pathlib.Path] = {}
        for path in files:
            model = load(path)
            name = skill_name(path, model)
            if name in models:
                raise SkillLibraryError(f'two skills named {name!r}: {sources[name]} and {path}')
            models[name], sources[name] = model, path
        return cls(models, sources)

    def first(self, skill: str, model_path: str) -> str:
        """Return the skill to start with: ``skill``, ``model_path``'s, or the first."""
        if skill:
            self.model(skill)  # refuses an unknown name
            return skill
        for name, path in self.files.items():
            if model_path and path == pathlib.Path(model_path):
                return name
        return self.names[0]

    @property
    def names(self) -> list[str]:
        """The skills, in the library's order."""
        return list(self.models)

    def model(self, name: str) -> Any:
        """Return the skill's model; refuse an unknown name, listing the known ones."""
        if name not in self.models:
            raise SkillLibraryError(f'unknown skill {name!r}: the library has '
                                    f'{", ".join(map(repr, self.models))}')
        return self.models[name]


def switch_plan(logic: GeneratorLogic) -> str:
    """How a switch away from ``logic`` happens: ``'rest'``, ``'stop'`` or ``'stopped'``."""
    if logic.state is GeneratorState.STOPPED:
        return 'stopped'
    if logic.state is GeneratorState.RUNNING and not logic.reached:
        return 'stop'
    return 'rest'


__all__ = ['SkillLibrary', 'SkillLibraryError', 'library_files', 'skill_name', 'switch_plan']
