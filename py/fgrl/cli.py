"""--help that shows each option's default once."""

from __future__ import annotations

import argparse


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's ArgumentDefaultsHelpFormatter, except where the help names its default itself
    ("default: the task's 1000") or there is none to show (None: the option is off or derived):
    there argparse would add a second, misleading "(default: None)"."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if action.default is None or "(default:" in text or text.startswith("default:"):
            return text
        return super()._get_help_string(action)
