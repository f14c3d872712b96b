"""What every command shares: the ``--set`` option, and one clear line instead of a traceback."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable


def add_set_option(parser: argparse.ArgumentParser, example: str) -> None:
    """``--set KEY=VALUE`` (repeatable): the one override grammar (``vla_lie_head.utils.config``)."""
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help=f"override a config field, the value parsed as YAML and checked against the field's "
                             f"type (repeatable), e.g. {example}")


def error_text(err: BaseException) -> str:
    """The message of an error as a sentence (a ``KeyError``'s ``str`` would be quoted)."""
    return str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)


def is_first_process() -> bool:
    """True outside a multi-process launch, and in its rank 0 (every rank raises the same refusal)."""
    return os.environ.get("RANK", "0") == "0"


def one_line_errors(prefix: str, body: Callable[[], int], errors: tuple[type[BaseException], ...],
                    code: int = 2, first_process_only: bool = False) -> int:
    """Run ``body``; an expected error (a configuration or input problem) becomes ``<prefix>error: <why>``."""
    try:
        return body()
    except errors as err:
        if not first_process_only or is_first_process():
            print(f"{prefix}error: {error_text(err)}", file=sys.stderr)
        return code
