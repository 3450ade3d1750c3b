"""The guarded import of Stone Soup that every Stone Soup bridge module starts with."""

from __future__ import annotations

#: The oldest Stone Soup whose types and simulators the bridge was written against.
MIN_VERSION = (1, 4)

_HINT = "install smcmc[stonesoup] (pip install 'smcmc[stonesoup]')"

try:
    import stonesoup
except ImportError as exc:  # pragma: no cover - exercised with the module hidden
    raise ImportError(
        f"smcmc.interop.stonesoup needs Stone Soup (stonesoup >= 1.4): {_HINT}"
    ) from exc


def _version(text: str) -> tuple[int, ...]:
    parts = []
    for piece in text.split(".")[:2]:
        digits = "".join(ch for ch in piece if ch.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts)


VERSION = getattr(stonesoup, "__version__", "0")
if _version(VERSION) < MIN_VERSION:
    raise ImportError(
        f"smcmc.interop.stonesoup needs stonesoup >= 1.4, found {VERSION}: {_HINT}"
    )
