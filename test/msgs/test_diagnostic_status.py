"""diagnostics: a DiagnosticArray's first status read back as key -> value."""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from dhc_ros.msgs.diagnostic_status import status_fields


def test_keys_level_and_message_of_the_first_status():
    st = DiagnosticStatus(level=DiagnosticStatus.WARN, message='lost',
                          values=[KeyValue(key='state', value='lost'), KeyValue(key='inliers', value='3')])
    fields = status_fields(DiagnosticArray(status=[st, DiagnosticStatus(message='other')]))
    assert fields == {'state': 'lost', 'inliers': '3', 'level': '1', 'message': 'lost'}


def test_an_empty_array_gives_no_fields():
    assert status_fields(DiagnosticArray()) == {}
