"""The handlers of ``python -m core``'s sub-commands, by subject; ``core.cli`` builds the
parser and runs them. May import every core sub-package but core.cli."""
