"""The packaged FMU as a file: fmpy's validation, the archive layout, the exported
functions, and the shipped C header compiled against the official FMI 2.0 headers."""

import ctypes
import os
import pathlib
import shutil
import subprocess
import zipfile

import pytest

from conftest import REPO_ROOT

FMI2_FUNCTIONS = [
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
    "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal",
    "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger",
    "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate", "fmi2GetDirectionalDerivative", "fmi2EnterEventMode",
    "fmi2NewDiscreteStates", "fmi2EnterContinuousTimeMode", "fmi2CompletedIntegratorStep",
    "fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives", "fmi2GetEventIndicators",
    "fmi2GetContinuousStates", "fmi2GetNominalsOfContinuousStates",
    "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2DoStep",
    "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus",
]

# Each function's pointer type from fmi2FunctionTypes.h, so that a prototype of the
# header that differs from the standard's fails to compile.
TYPE_CHECK = "\n".join(f"    {name}TYPE *p_{name} = {name};" for name in FMI2_FUNCTIONS)


def test_there_are_44_functions():
    assert len(set(FMI2_FUNCTIONS)) == 44


def test_validate_fmu_finds_nothing(fmu_path):
    from fmpy.validation import validate_fmu

    assert validate_fmu(fmu_path) == []


def test_archive_layout(fmu_path, model_description):
    with zipfile.ZipFile(fmu_path) as z:
        names = set(z.namelist())
        for required in [
            "modelDescription.xml",
            "binaries/linux64/AssistedController.so",
            "documentation/index.html",
            "documentation/AssistedController.h",
            "resources/problem.json",
        ]:
            assert required in names
        header = z.read("documentation/AssistedController.h").decode()
        doc = z.read("documentation/index.html").decode()
    committed = (REPO_ROOT / "controller-fmu/include/AssistedController.h").read_text()
    assert header == committed, "the FMU ships a header other than the committed one"
    assert model_description.guid in doc
    assert model_description.coSimulation.modelIdentifier == "AssistedController"
    assert model_description.defaultExperiment.stepSize == "0.05"
    names = [v.name for v in model_description.modelVariables]
    for name in ["problem", "cloud_url", "edge_url", "horizons", "deadline_ms", "selection",
                 "fanout", "setpoint_limit", "api_key", "y[1]", "y[2]", "r", "u[1]",
                 "mode", "horizon", "beta", "x_hat[1]", "x_hat[2]", "x_hat[3]"]:
        assert name in names


def test_all_44_functions_are_exported(unzipped):
    lib = ctypes.CDLL(os.path.join(unzipped, "binaries/linux64/AssistedController.so"))
    missing = [name for name in FMI2_FUNCTIONS if not hasattr(lib, name)]
    assert missing == []
    lib.fmi2GetVersion.restype = ctypes.c_char_p
    lib.fmi2GetTypesPlatform.restype = ctypes.c_char_p
    assert lib.fmi2GetVersion() == b"2.0"
    assert lib.fmi2GetTypesPlatform() == b"default"


def _fmi_headers():
    import fmpy

    path = pathlib.Path(fmpy.__file__).parent / "c-code"
    assert (path / "fmi2Functions.h").is_file(), f"fmpy ships no fmi2Functions.h in {path}"
    return path


def _compiler(name):
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} is needed to compile the FMU's header and is not installed")
    return path


@pytest.mark.parametrize(
    "includes",
    [
        ["AssistedController.h"],
        ["fmi2Functions.h", "AssistedController.h"],
        ["AssistedController.h", "fmi2Functions.h"],
    ],
)
@pytest.mark.parametrize("language", ["c", "c++"])
def test_header_compiles_with_the_official_headers(unzipped, tmp_path, includes, language):
    header_dir = pathlib.Path(unzipped) / "documentation"
    source = tmp_path / ("check.c" if language == "c" else "check.cpp")
    lines = [f'#include "{h}"' for h in includes]
    source.write_text("\n".join(lines) + f"\nint main(void) {{\n{TYPE_CHECK}\n    return 0;\n}}\n")
    if language == "c":
        cmd = [_compiler("gcc"), "-std=c99", "-pedantic"]
    else:
        cmd = [_compiler("g++"), "-std=c++11"]
    cmd += ["-Wall", "-Wextra", "-Werror", "-Wno-unused-variable",
            f"-I{_fmi_headers()}", f"-I{header_dir}", "-c", str(source), "-o",
            str(tmp_path / "check.o")]
    result = subprocess.run(cmd, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_a_c_program_links_and_calls_the_binary(unzipped, tmp_path):
    """Links a C program against the FMU's library through the shipped header and runs
    one instance from C (NULL logger) to the first step; without the resources folder
    (the spec the FMU is made for) fmi2Instantiate returns NULL."""
    lib_dir = pathlib.Path(unzipped) / "binaries/linux64"
    source = tmp_path / "run.c"
    source.write_text(r'''
#include <stdio.h>
#include <string.h>
#include "AssistedController.h"

int main(int argc, char **argv) {
    fmi2CallbackFunctions cb;
    memset(&cb, 0, sizeof cb);
    if (fmi2Instantiate("c", fmi2CoSimulation, argv[1], "", &cb, fmi2False, fmi2False)) return 8;
    fmi2Component c = fmi2Instantiate("c", fmi2CoSimulation, argv[1], argv[2], &cb, fmi2False, fmi2False);
    if (!c) return 2;
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK) return 3;
    if (fmi2EnterInitializationMode(c) != fmi2OK) return 4;
    if (fmi2ExitInitializationMode(c) != fmi2OK) return 5;
    if (fmi2DoStep(c, 0.0, 0.05, fmi2True) != fmi2OK) return 6;
    if (fmi2DoStep(c, 0.05, 0.5, fmi2True) != fmi2Error) return 7;
    fmi2FreeInstance(c);
    printf("%s %d\n", fmi2GetVersion(), argc);
    return 0;
}
''')
    exe = tmp_path / "run"
    build = subprocess.run(
        [_compiler("gcc"), "-std=c99", "-Wall", "-Werror", f"-I{_fmi_headers()}",
         f"-I{pathlib.Path(unzipped) / 'documentation'}", str(source), "-o", str(exe),
         str(lib_dir / "AssistedController.so"), f"-Wl,-rpath,{lib_dir}"],
        capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    from fmpy import read_model_description

    guid = read_model_description(unzipped).guid
    resources = (pathlib.Path(unzipped) / "resources").as_uri()
    run = subprocess.run([str(exe), guid, resources], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, (run.returncode, run.stderr)
    assert run.stdout.strip() == "2.0 3"
