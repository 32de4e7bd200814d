"""Clients of the service: submit runs, ask for the hydrostatic check, replay recordings.

They speak only the documented protocol (docs/protocol.md, ``sph_service.protocol``)
and read recordings with ``sph_service.observers.recovery``; rendering and the scalar
plots need no service. The scripts in ``clients/`` and the ``sph-service submit |
hydrostatic | replay`` subcommands are thin front doors to ``sph_service.clients.cli``.
"""
