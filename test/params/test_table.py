"""ParamTable: validation as rclpy checks a declared parameter, plus choices and array rules."""

import math

import pytest

from dhc_ros.params.docs import TABLES
from dhc_ros.params.table import Param, ParameterError, ParamTable, type_name


def test_types_are_the_ros_types_of_the_defaults():
    assert [type_name(v) for v in (True, 1, 1.0, 'a', (1.0, 2.0), (1, 2), ())] == [
        'bool', 'integer', 'double', 'string', 'double array', 'integer array', 'empty array']


def test_an_int_for_a_double_is_refused_with_the_yaml_hint():
    p = Param('gain', 1.0, 'a gain', 0.0, 2.0)
    assert 'decimal point' in p.problem(1)


@pytest.mark.parametrize('value, ok', [(0.5, True), (2.0, True), (0.5 * (1 - 1e-7), True),
                                       (0.5 * (1 - 1e-5), False), (2.0001, False), (math.nan, False),
                                       (math.inf, False)])
def test_float_bounds_are_inclusive_with_rclpys_tolerance(value, ok):
    assert (Param('x', 1.0, 'x', 0.5, 2.0).problem(value) is None) is ok


@pytest.mark.parametrize('value, ok', [(5, True), (7, True), (101, True), (6, False), (3, False),
                                       (103, False)])
def test_integer_step_from_low_like_an_integer_range(value, ok):
    assert (Param('w', 11, 'odd window', 5, 101, step=2).problem(value) is None) is ok


def test_arrays_have_length_and_element_bounds():
    p = Param('size', (1.0, 2.0), 'size', 0.001, 10.0, length=2)
    assert p.problem([3.0, 4.0]) is None
    assert '2 elements' in p.problem([1.0])
    assert 'elements must be in' in p.problem([1.0, 0.0])
    assert 'elements must be in' in p.problem([1.0, math.nan])


def test_a_default_that_its_own_rules_refuse_is_a_definition_error():
    with pytest.raises(ValueError, match='default of x'):
        Param('x', 5.0, 'x', 0.0, 1.0)
    with pytest.raises(ValueError, match='defined twice'):
        ParamTable('n', (Param('a', 1, 'a'), Param('a', 2, 'a')))


def test_validate_names_the_parameter_and_rules_run_after_the_fields():
    t = ParamTable('n', (Param('lo', 1, 'lo', 0, 10), Param('hi', 2, 'hi', 0, 10)),
                   rules=(lambda p: None if p['hi'] >= p['lo'] else 'hi must be >= lo',))
    assert t.validate(t.defaults()) == {'lo': 1, 'hi': 2}
    with pytest.raises(ParameterError, match='parameter lo'):
        t.validate({'lo': 11, 'hi': 2})
    with pytest.raises(ParameterError, match='hi must be >= lo'):
        t.validate({'lo': 5, 'hi': 2})
    with pytest.raises(ParameterError, match='missing'):
        t.validate({'lo': 5})
    assert t.resolve({'hi': 7, 'not_mine': 1}) == {'lo': 1, 'hi': 7}


@pytest.mark.parametrize('table', TABLES.values(), ids=list(TABLES))
def test_every_table_accepts_its_defaults_and_documents_every_parameter(table):
    assert table.validate(table.defaults())
    for p in table.params:
        assert p.description and p.name.islower()
        if p.choices:
            assert p.default in p.choices


def test_a_name_two_nodes_declare_means_the_same_in_both():
    # The shipped files are `/**` sections: one file may reach every node.
    seen = {}
    for table in TABLES.values():
        for p in table.params:
            if p.name in seen:
                other = seen[p.name]
                same = ('type', 'default', 'low', 'high', 'step', 'choices', 'length')
                assert [getattr(p, k) for k in same] == [getattr(other, k) for k in same], p.name
            seen[p.name] = p


def test_arrays_as_the_parameter_service_hands_them_over():
    # A value set through the service arrives as array.array (rclpy) or a numpy array.
    import array

    import numpy as np

    p = Param('n', (1.0, 0.0, 1.0), 'normal', length=3)
    assert p.problem(array.array('d', [0.5, 0.0, 0.5])) is None
    assert p.problem(np.array([0.5, 0.0, 0.5])) is None
    assert '3 elements' in p.problem(array.array('d', [0.5, 0.0]))
