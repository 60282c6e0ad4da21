"""Messages that name a setting, in the words of the surface that shows them: a refusal or a
warning of a verb says `allow_training_episodes=True` to an api caller and
`--allow-training-episodes` on the command line. A message is written once, as parts (text and
`Named` settings); as a str it is the api's words, and the CLI writes each `Named` as its own
option (cli/words.py: `said`). Nothing else translates: the name is the setting's field (the
api's keyword), whatever the command calls it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

_NO_VALUE = object()  # a setting named without a value ("--d", "d")


@dataclass(frozen=True)
class Named:
    """A setting (or argument) a message names, by its api name, with the value it names where
    it names one: api words `d`, `d=0.5`, `allow_training_episodes=True`."""

    name: str
    value: object = _NO_VALUE

    @property
    def has_value(self) -> bool:
        return self.value is not _NO_VALUE

    def api(self) -> str:
        return f"{self.name}={self.value!r}" if self.has_value else self.name


class Worded(str):
    """A message of text and Named parts: the str is the api's words; `words(render)` writes
    each Named as `render` says (the CLI's options). Joined to text with +, it stays one."""

    parts: tuple

    def __new__(cls, *parts):
        flat = []
        for part in parts:
            flat.extend(part.parts if isinstance(part, Worded) else [part])
        text = "".join(part.api() if isinstance(part, Named) else str(part) for part in flat)
        made = super().__new__(cls, text)
        made.parts = tuple(flat)
        return made

    def words(self, render: Callable[[Named], str]) -> str:
        return "".join(
            render(part) if isinstance(part, Named) else str(part) for part in self.parts
        )

    def __add__(self, other):
        return Worded(self, other) if isinstance(other, str) else NotImplemented

    def __radd__(self, other):
        return Worded(other, self) if isinstance(other, str) else NotImplemented

    def __reduce__(self):  # kept whole across a process pool (a task's refusal)
        return (Worded, self.parts)


def in_words(text, render: Callable[[Named], str]) -> str:
    """`text` with its Named parts written by `render` (plain text as it is)."""
    return text.words(render) if isinstance(text, Worded) else str(text)
