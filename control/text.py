"""Messages with a code and arguments, rendered in the reader's language by the client.

Every layer raises errors and writes alarms, refusal reasons and step texts that a
technician reads. The engine serves clients in different languages at once (a technician
in Chinese and a visiting engineer in English on the same bench), so it must not render
them itself: it sends the message's *code* -- its English template, the gettext msgid --
and its arguments, and each client renders them in its own language
(:func:`app.i18n.render`).

:class:`Msg` is a ``str`` (its English rendering), so everything that treats a message as
text -- logs, ``str(exc)``, tests that match the English -- keeps working unchanged, while
whoever knows about languages reads :attr:`Msg.template` and :attr:`Msg.args`.

Decision: the template is the code. A separate symbolic code (``E_GATE_RANGE``) would be
a second name for the same thing that can drift from its text; gettext's msgid is the
English sentence, and the catalog check (``tests/app/test_i18n.py``) fails when a template
has no translation or a translation changes its placeholders.

Arguments are numbers, strings, ``None``, booleans, other :class:`Msg` (rendered in the
same language) or lists of these; they are formatted with the template's format specs
(``{value:g}``, ``{name!r}``). A template is always formatted, so a literal brace is
written ``{{`` even in a message without arguments.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

Arg = Any  # int | float | str | bool | None | Msg | list[Arg]


class Msg(str):
    """A message: the English rendering (the ``str`` value), :attr:`template` (the code,
    a ``str.format`` template) and :attr:`args` (named arguments)::

        raise ValueError(Msg("{field} must be within {range}, got {value!r}",
                             field="gate_mm", range="[1, 100] mm", value=200))

    ``Msg`` is the extractor's keyword: its first argument goes into the catalog."""

    template: str
    args: dict[str, Arg]

    def __new__(cls, template: str, /, **args: Arg) -> Msg:
        # an exception as an argument is its message (the code if it carries one)
        args = {k: (message_of(v) or str(v)) if isinstance(v, BaseException) else v
                for k, v in args.items()}
        self = super().__new__(cls, template.format(**args))
        self.template = template
        self.args = args
        return self

    def __reduce__(self) -> tuple[Any, ...]:  # pickles (process pools) keep the code
        return (_rebuild, (self.template, self.args))

    def payload(self) -> dict[str, Any]:
        """JSON form ``{"t": template, "a": {name: value}}`` (nested messages too)."""
        return {"t": self.template, "a": {k: _arg_payload(v) for k, v in self.args.items()}}

    @classmethod
    def from_payload(cls, data: Mapping[str, Any]) -> Msg:
        """Inverse of :meth:`payload`; ``ValueError`` naming what is malformed."""
        template, args = data.get("t"), data.get("a", {})
        if not isinstance(template, str) or not isinstance(args, Mapping):
            raise ValueError(Msg("message payload needs 't' (text) and 'a' (object), got "
                                 "{data}", data=repr(data)))
        return cls(template, **{str(k): _arg_from_payload(v) for k, v in args.items()})


def _rebuild(template: str, args: dict[str, Arg]) -> Msg:
    return Msg(template, **args)


def _arg_payload(value: Arg) -> Any:
    if isinstance(value, Msg):
        return {"msg": value.payload()}
    if isinstance(value, list | tuple):
        return [_arg_payload(v) for v in value]
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return str(value)  # a path, an enum: its text (JSON has no other form)


def _arg_from_payload(value: Any) -> Arg:
    if isinstance(value, dict) and set(value) == {"msg"}:
        return Msg.from_payload(value["msg"])
    if isinstance(value, list):
        return [_arg_from_payload(v) for v in value]
    return value


def message_of(value: object) -> Msg | None:
    """The :class:`Msg` an exception (its first argument) or a value carries, if any."""
    if isinstance(value, Msg):
        return value
    if isinstance(value, BaseException) and value.args and isinstance(value.args[0], Msg):
        return value.args[0]
    return None


def text_of(value: object) -> str:
    """What to pass on when re-raising or forwarding ``value``: its :class:`Msg` (the
    code travels on) or, without one, its text. ``str(exc)`` would drop the code
    (``str()`` of a ``str`` subclass is a plain ``str``)."""
    return message_of(value) or str(value)


def from_field(data: Mapping[str, Any], key: str) -> Any:
    """Text field ``key`` of a message received from the engine or read from the store
    as a :class:`Msg` again when its code came with it (``data[key + "_msg"]``, see
    ``app.engine._json.with_codes``), else ``data.get(key)`` as it is: so what is built
    around it renders in the reader's language."""
    payload = data.get(f"{key}_msg")
    if isinstance(payload, Mapping):
        try:
            return Msg.from_payload(payload)
        except ValueError:
            pass
    return data.get(key)
