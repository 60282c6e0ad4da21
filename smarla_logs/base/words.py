"""Messages that name a setting, in the words of the surface that shows them: a refusal or a
warning of a verb says `allow_training_episodes=True` to an api caller and
`--allow-training-episodes` on the command line. A message is written once, as parts (text and
`Named` settings); as a str it is the api's words, and the CLI writes each `Named` as its own
option (cli/words.py: `said`). Nothing else translates: the name is the setting's field (the
api's keyword) and the command's parameter of that name, whatever option it makes; where the
api says it otherwise (a context manager, `strict_reading(True)`, for the command's `--strict`;
another keyword), the Named carries the api's words too."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

_NO_VALUE = object()  # a setting named without a value ("--d", "d")


@dataclass(frozen=True)
class Named:
    """A setting (or argument) a message names, by its api name, with the value it names where
    it names one: api words `d`, `d=0.5`, `allow_training_episodes=True`; `api_words` where the
    api's are not those (`strict_reading(True)`: the command's `strict` is no keyword there)."""

    name: str
    value: object = _NO_VALUE
    api_words: str | None = None

    @property
    def has_value(self) -> bool:
        return self.value is not _NO_VALUE

    def api(self) -> str:
        if self.api_words is not None:
            return self.api_words
        return f"{self.name}={self.value!r}" if self.has_value else self.name


class Verbatim(str):
    """A value written as it is in either words (`confidence=C`, `--confidence C`: a
    placeholder; a value quoted already), not as its repr."""

    def __repr__(self) -> str:
        return str(self)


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


def message_of(exc: BaseException) -> str:
    """An error's message, a Worded one kept whole (str(exc) otherwise)."""
    message = exc.args[0] if exc.args else None
    return message if isinstance(message, Worded) else str(exc)


def replaced(text, old: str, new: str):
    """`text` with `old` replaced by `new` in its text (a Worded one stays Worded)."""
    if isinstance(text, Worded):
        parts = (p if isinstance(p, Named) else str(p).replace(old, new) for p in text.parts)
        return Worded(*parts)
    return str(text).replace(old, new)


def in_words(text, render: Callable[[Named], str]) -> str:
    """`text` with its Named parts written by `render` (plain text as it is)."""
    return text.words(render) if isinstance(text, Worded) else str(text)
