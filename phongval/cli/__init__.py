"""phongval's command line: `args` builds the parser and turns arguments into typed options, `main` runs each
subcommand through the library and prints; nothing else lives here (the library never prints or parses)."""

from .commands import main

__all__ = ["main"]
