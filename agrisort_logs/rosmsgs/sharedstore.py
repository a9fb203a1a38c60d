"""Type stores whose compiled (de)serialisers are shared by every store of the process.

rosbags compiles Python (de)serialisers for a message type the first time a store uses it, a few
milliseconds a type: about 50 ms for the types of one ``process`` run, and building the store with the
carried foxglove_msgs and vision_msgs definitions takes another 10 ms. A batch worker processes one
recording after another, each with a fresh store (a recording may embed definitions of its own), so it
paid that again for every recording: on the batch benchmark's 250-frame recordings, a quarter of a
millisecond a frame.

:class:`SharingTypestore` keeps the stores apart (each has its own types and definitions, and what one
registers no other sees) but takes a type's compiled functions from an earlier store of the process
wherever the type's definition and those of every type it contains are the same: the generated code
depends on nothing else, so what it reads and writes is byte for byte what a fresh compile's would.
"""

from __future__ import annotations

import threading
from dataclasses import replace
from typing import Any

from rosbags.interfaces import Msgdef, Nodetype
from rosbags.typesys.store import Typestore

__all__ = ["SharingTypestore", "clone_store"]

_COMPILED: dict[tuple[Any, ...], Msgdef[object]] = {}
"""Compiled message definitions of this process, by type name and the definitions they depend on."""
_LOCK = threading.Lock()


def _nested(desc: Any) -> str | None:
    """The message type a field descriptor names, directly or as its array or sequence element."""
    kind, payload = desc
    if kind == Nodetype.NAME:
        return str(payload)
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        return _nested(payload[0])
    return None


class SharingTypestore(Typestore):
    """A rosbags :class:`~rosbags.typesys.store.Typestore` that reuses other stores' compiled types.

    Behaves as a plain store in everything; only :meth:`get_msgdef` looks for a compile of the same
    definitions before compiling one.
    """

    def _signature(self, typename: str) -> tuple[Any, ...]:
        """The type's name and the definitions of it and of every type it contains, in a fixed order."""
        seen: dict[str, Any] = {}
        todo = [typename]
        while todo:
            name = todo.pop()
            if name in seen:
                continue
            seen[name] = self.fielddefs[name]
            for _field, desc in self.fielddefs[name][1]:
                sub = _nested(desc)
                if sub is not None and sub not in seen:
                    todo.append(sub)
        return (typename, repr(sorted(seen.items())))

    def get_msgdef(self, typename: str) -> Msgdef[object]:
        """The message definition of ``typename`` with its (de)serialisers, compiled once per process."""
        found = self.cache.get(typename)
        if found is not None:
            return found
        key = self._signature(typename)
        with _LOCK:
            shared = _COMPILED.get(key)
        if shared is None:
            shared = super().get_msgdef(typename)
            with _LOCK:
                _COMPILED.setdefault(key, shared)
            return shared
        cls = self.types[typename]
        msgdef = shared if shared.cls is cls else replace(shared, cls=cls)  # messages of this store's class
        self.cache[typename] = msgdef
        return msgdef


def clone_store(template: Typestore) -> SharingTypestore:
    """A new store with ``template``'s types and definitions (later registrations stay in the copy)."""
    store = SharingTypestore(max_sequence_length=template.max_sequence_length)
    store.fielddefs.update(template.fielddefs)
    store.types.update(template.types)
    return store
