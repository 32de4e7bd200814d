"""The long-lived zenoh service: ``sph-service serve`` (docs/service.md, docs/protocol.md).

It runs scenes submitted over zenoh in a bounded pool, publishes their live state and
records every run to MCAP and rerun. The engine stays free of I/O: the publisher and
the recorders are observers attached through the runner.
"""

from sph_service.service.server import Service, ServiceOptions

__all__ = ["Service", "ServiceOptions"]
