"""``cormorant/data/web/types.gen.js``: the shapes the page reads, as JSDoc typedefs (generated).

The bus's messages (every type of :data:`cormorant.msgs.types.MESSAGE_TYPES`) and the dashboard's
own answers the page reads (alarms, the health, the replay, the checklist), from the JSON Schemas
their pydantic models declare (:func:`cormorant.msgs.schema.jsdoc_typedefs`). The page's scripts
start with ``// @ts-check`` and import these with ``@typedef {import("./types.gen.js").X}``, so a
TypeScript checker (``make web-check``) holds them to the shapes; ``tests/bus/test_bus.py`` fails
when the file is stale. Regenerate with ``cormorant config --web-types >
service/cormorant/data/web/types.gen.js``.
"""

from __future__ import annotations

from cormorant.dashboard.alarms import Alarm
from cormorant.dashboard.checklist import ChecklistResult
from cormorant.dashboard.models import (
    Chart,
    EventsAnswer,
    Health,
    LeaseInfo,
    Meta,
    TrialMoment,
    TrialTimelineAnswer,
    WhoAmI,
)
from cormorant.msgs.schema import jsdoc_typedefs
from cormorant.msgs.types import MESSAGE_TYPES
from cormorant.record.index import TrialInfo

HEADER = """// @ts-check
// GENERATED FILE, do not edit: `cormorant config --web-types > types.gen.js` (the page's folder)
// (from the JSON Schemas of service/cormorant/msgs/types.py and the dashboard's answers;
// tests/bus/test_bus.py fails when it is stale).
"""
#: the dashboard's answers the page reads, beside the bus's messages
PAGE_MODELS = (
    Alarm,
    ChecklistResult,
    Chart,
    EventsAnswer,
    Health,
    LeaseInfo,
    Meta,
    TrialInfo,
    TrialMoment,
    TrialTimelineAnswer,
    WhoAmI,
)


def web_types_js() -> str:
    body = jsdoc_typedefs([*MESSAGE_TYPES.values(), *PAGE_MODELS])
    return HEADER + "\n" + body + "\nexport {};\n"
