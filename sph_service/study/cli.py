"""`sph-service study ...`: mounted by the main CLI through :func:`add_study_parser`."""

from __future__ import annotations


def add_study_parser(sub) -> None:
    """Add ``study accuracy`` to the top-level subparsers ``sub``."""
    from . import accuracy

    p = sub.add_parser("study", help="studies that measure the engine (accuracy against cost)")
    ssub = p.add_subparsers(dest="study", required=True, metavar="STUDY")
    a = ssub.add_parser("accuracy", help="what each accuracy choice costs in time (issue 6)",
                        description=accuracy.__doc__.split("\n\n")[0])  # fmt: skip
    accuracy.add_arguments(a)
    a.set_defaults(func=accuracy.main)
