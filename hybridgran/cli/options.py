"""Options and help text shared by the commands, so each is spelt one way."""

import re

_ROLE = re.compile(r":(?:mod|func|class|data|meth|attr):`~?([^`]+)`")


def add_set(parser, example="sph.spacing_m=0.002"):
    """``--set SECTION.KEY=VALUE ...``: scene overrides, several after one flag or the flag repeated."""
    parser.add_argument(
        "--set",
        action="extend",
        nargs="+",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help=f"override scene values (SI units, as in the scene file), e.g. --set {example}",
    )


def plain(doc):
    """A docstring as help text: Sphinx roles and ``literals`` as plain words."""
    return _ROLE.sub(r"\1", doc).replace("``", "")
