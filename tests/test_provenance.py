"""The machine line of result files names the CPU generation, not only its brand."""

from openmm_kernelbd.provenance import cpu_name, describe_machine

ZEN1 = """processor\t: 0
vendor_id\t: AuthenticAMD
cpu family\t: 23
model\t\t: 1
model name\t: AMD EPYC
stepping\t: 2

processor\t: 1
vendor_id\t: AuthenticAMD
cpu family\t: 25
model\t\t: 1
model name\t: AMD EPYC 7763
"""


def test_family_and_model_come_with_the_name_from_the_first_processor():
    assert cpu_name(ZEN1) == "AMD EPYC (family 23 model 1)"


def test_a_name_without_family_stays_as_it_is_and_no_name_gives_none():
    assert cpu_name("model name\t: Some CPU\n") == "Some CPU"
    assert cpu_name("processor\t: 0\n") is None


def test_describe_machine_names_the_versions():
    line = describe_machine()
    assert " x " in line and "openmm" in line and "numba" in line
