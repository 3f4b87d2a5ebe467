"""Run records: the machine a number was measured on must be identifiable from its JSON."""

from robo_asym.io import cpu_features, machine_info

EPYC = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC
flags\t\t: fpu sse2 avx avx2 fma

processor\t: 1
model name\t: AMD EPYC
flags\t\t: fpu sse2 avx avx2 fma
"""

XEON = """processor\t: 0
model name\t: Intel(R) Xeon(R) Platinum 8481C CPU @ 2.70GHz
flags\t\t: avx2 avx512f avx512_bf16 amx_bf16 amx_tile
"""


def test_cpu_features_name_the_model_and_native_bfloat16():
    assert cpu_features(EPYC) == {"cpu_model": "AMD EPYC", "cpu_bf16": False}
    assert cpu_features(XEON) == {"cpu_model": "Intel(R) Xeon(R) Platinum 8481C CPU @ 2.70GHz", "cpu_bf16": True}
    assert cpu_features("") == {}


def test_machine_info_carries_the_cpu_where_linux_reports_it():
    info = machine_info()
    assert info["cpu_count"] >= 1 and isinstance(info["python"], str)
    if cpu_features():  # Linux
        assert isinstance(info["cpu_model"], str) and isinstance(info["cpu_bf16"], bool)
