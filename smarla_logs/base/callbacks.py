"""The one way to take an optional callback: a parameter `on_x=None`, called as
`(on_x or ignore)(...)` (or bound once, `report = on_x or ignore`), never tested for None
before each call."""


def ignore(*_args, **_kwargs) -> None:
    """The callback nobody asked for: does nothing."""
