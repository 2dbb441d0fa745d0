"""diagnostic_msgs/DiagnosticArray: the status the nodes publish, read back as key -> value."""

from __future__ import annotations

__all__ = ['status_fields']


def status_fields(msg) -> dict[str, str]:
    """Key -> value of the first status of a DiagnosticArray, plus 'level' and 'message'."""
    if not msg.status:
        return {}
    st = msg.status[0]
    out = {kv.key: kv.value for kv in st.values}
    out['level'] = str(int.from_bytes(st.level, 'little') if isinstance(st.level, bytes) else st.level)
    out['message'] = st.message
    return out
