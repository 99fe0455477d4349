"""The agent: collector, inference loop, action buffer and publisher on one event loop.

The records, tick grid and buffer live in `rtvla.core`; their names stay importable here.
"""

from rtvla.core import (  # noqa: F401  (old public names, kept for one release)
    ActionBuffer,
    Chunk,
    Contribution,
    Observation,
    PolicyReply,
    PolicyRequest,
    PublishedAction,
    RequestPlan,
    TickGrid,
)
