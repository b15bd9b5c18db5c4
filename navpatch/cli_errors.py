"""The CLI's one error handler: a user's mistake is one line on stderr, a bug too unless --debug.

``App`` is the ``navpatch`` Typer application; calling it (the console script does) runs the
command inside one ``try`` that turns what went wrong into ``error: <file>:<field or line>:
<what is wrong>`` and an exit status: 1 for a configuration, layout, file or connection error, 2
for a usage error (an unknown option, a value outside its choices: typer's status, kept), 130
for Ctrl-C. The global ``--debug`` lets the exception through with its traceback instead.
"""

from __future__ import annotations

import re
import sys
from typing import Annotated, Any

import typer
import yaml
from pydantic import ValidationError

from navpatch.errors import UserError, from_validation, from_yaml

try:  # typer 0.2x carries its own click; its exceptions are not click's
    from typer._click import exceptions as click
except ImportError:  # pragma: no cover - an older typer on the real click
    from click import exceptions as click

DEBUG_HELP = "show the traceback of an error instead of its one line"


class App(typer.Typer):
    """A Typer app whose call prints errors as one line and exits with their status."""

    debug = False

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        kwargs["standalone_mode"] = False
        try:
            rv = super().__call__(*args, **kwargs)
        except click.UsageError as exc:
            if type(exc).__name__ == "NoArgsIsHelpError":  # no_args_is_help: the help, as typer
                exc.show()
                sys.exit(exc.exit_code)
            sys.exit(_report(usage_line(exc), 2))
        except click.ClickException as exc:
            sys.exit(_report(f"error: {exc.format_message()}", exc.exit_code))
        except typer.Abort:
            sys.exit(_report("error: aborted", 1))
        except Exception as exc:
            if App.debug:
                raise
            sys.exit(_report(error_line(exc), 1))
        sys.exit(rv if isinstance(rv, int) else 0)


def global_options(
    debug: Annotated[bool, typer.Option("--debug", help=DEBUG_HELP)] = False,
) -> None:
    """Options before the command: ``navpatch --debug replay ...``."""
    App.debug = debug


def _report(line: str, status: int) -> int:
    sys.stderr.write(line + "\n")
    sys.stderr.flush()
    return status


def usage_line(exc: click.UsageError) -> str:
    """A usage error as one line that names the option and where the help is."""
    hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
    if isinstance(exc, click.BadParameter) and not isinstance(exc, click.MissingParameter):
        name = exc.param_hint or ("/".join(exc.param.opts) if exc.param is not None else None)
        if isinstance(name, list | tuple):
            name = "/".join(name)
        where = f"{name.strip(chr(39))}: " if name else ""
        text = " ".join(exc.message.removeprefix("Value error, ").split())
        return f"error: {where}{text}{hint}"
    return f"error: {' '.join(exc.format_message().split())}{hint}"


def user_error(exc: BaseException) -> UserError | None:
    """``exc`` as a user's mistake, or None where it is a bug."""
    if isinstance(exc, UserError):
        return exc
    if isinstance(exc, ValidationError):
        return from_validation(exc, None)
    if isinstance(exc, yaml.YAMLError):
        return from_yaml(exc, "<yaml>")
    if isinstance(exc, OSError) and exc.filename is not None:
        return UserError(exc.strerror or str(exc), exc.filename)
    if type(exc).__name__ == "ZError" and "connect" in str(exc):  # zenoh's; not imported here
        endpoints = ", ".join(re.findall(r"Single\(([^)]+)\)", str(exc))) or None
        hint = "start one (navpatch up) or name another (--connect, zenoh.connect)"
        return UserError(f"no Zenoh router answers; {hint}", endpoints)
    if isinstance(exc, ValueError | ConnectionError | TimeoutError):
        return UserError(str(exc) or type(exc).__name__)
    return None


def error_line(exc: BaseException) -> str:
    """The one line for ``exc``: the user's mistake, or a bug named with how to see more."""
    err = user_error(exc)
    if err is not None:
        return err.line()
    text = " ".join(str(exc).split())
    return f"error: internal error, {type(exc).__name__}: {text} (--debug shows the traceback)"
