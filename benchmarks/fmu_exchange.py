"""Cost of one mechanics-FMU exchange (FmuCoupling.advance: inputs in, doStep,
outputs out) as the twin pays it, per drive FMU, through the compiled
single-call exchange (grabtwin/fmu_bridge/exchange.c) and through the plain
ctypes calls used where no compiler is found.

The inputs are those a full-hydraulics replay of the log gave each FMU, so
the FMUs do the work they do in the twin (valve moving, pressures
oscillating). Both paths run interleaved, median of --repeats, one core.

FMI 2.0 against FMI 3.0: one tiny C model (a first-order lag, the three
inputs in, an effort and two pressures out, nothing else to compute) is
built here with gcc twice, as an FMI 2.0 and as an FMI 3.0 co-simulation
FMU, and exchanged 20000 times through each path, so the figures are the
exchange's own cost per FMI version.

    python benchmarks/fmu_exchange.py [--repeats 7] [--log NAME] [--backend mujoco] [--skip-replay]
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import statistics
import subprocess
import tempfile
import time
import zipfile
from pathlib import Path
from unittest import mock

import grabtwin.fmu_bridge.coupling as coupling_module
from grabtwin.fmu_bridge import FmuCoupling
from grabtwin.io.datasheet import load_datasheet
from grabtwin.io.machine_log import read_log
from grabtwin.twin import replay as replay_module

SAMPLES = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"


def record_inputs(ds, log, backend: str):
    """Per FMU (model identifier): the coupling's opening arguments and every advance() call."""
    opened, calls = {}, {}
    original_init, original_advance = FmuCoupling.__init__, FmuCoupling.advance

    def init(self, mapping, **kwargs):
        original_init(self, mapping, **kwargs)
        opened[self.bound.model_identifier] = (mapping, kwargs)

    def advance(self, t, dt, **signals):
        calls.setdefault(self.bound.model_identifier, []).append((t, dt, signals))
        return original_advance(self, t, dt, **signals)

    with mock.patch.object(FmuCoupling, "__init__", init), mock.patch.object(FmuCoupling, "advance", advance):
        replay_module.replay(ds, log, replay_module.ReplayOptions(backend=backend, hydraulics="full"))
    return opened, calls


@contextlib.contextmanager
def _patched():
    with mock.patch.object(coupling_module, "fmi2_exchange", lambda: None), \
            mock.patch.object(coupling_module, "fmi3_exchange", lambda: None):
        yield


def time_exchanges(mapping, kwargs, calls, compiled: bool) -> float:
    """Microseconds per advance() over the recorded calls."""
    patch = contextlib.nullcontext() if compiled else _patched()
    with patch, FmuCoupling(mapping, **kwargs) as c:
        if compiled != (c._fast is not None):
            raise SystemExit("the compiled exchange could not be built here (no gcc?)")
        advance = c.advance
        start = time.perf_counter()
        for t, dt, signals in calls:
            advance(t, dt, **signals)
        return (time.perf_counter() - start) / len(calls) * 1e6


LAG_C = r"""
#include <stdlib.h>
#include <string.h>
#ifdef BUILD_FMI3
#include "fmi3Functions.h"
#define STATUS fmi3Status
#define OK fmi3OK
#else
#include "fmi2Functions.h"
#define STATUS fmi2Status
#define OK fmi2OK
#endif
/* vr 0..2 inputs (position, rate, valve), 3..5 outputs (effort, p_a, p_b), 6 time constant */
typedef struct { double v[7]; } lag_t;

static STATUS get(lag_t *m, const unsigned *vr, size_t n, double *out)
{ size_t i; for (i = 0; i < n; i++) out[i] = m->v[vr[i]]; return OK; }
static STATUS set(lag_t *m, const unsigned *vr, size_t n, const double *in)
{ size_t i; for (i = 0; i < n; i++) m->v[vr[i]] = in[i]; return OK; }
static STATUS step(lag_t *m, double h)
{
    double a = h / (m->v[6] + h);
    m->v[3] += a * (1e4 * m->v[2] - m->v[3]);
    m->v[4] = 5e6 + 1e3 * m->v[0];
    m->v[5] = 5e6 - 1e3 * m->v[1];
    return OK;
}
static lag_t *make(void) { lag_t *m = calloc(1, sizeof *m); if (m) m->v[6] = 0.05; return m; }

#ifdef BUILD_FMI3
fmi3Instance fmi3InstantiateCoSimulation(fmi3String a, fmi3String b, fmi3String c, fmi3Boolean d, fmi3Boolean e,
    fmi3Boolean f, fmi3Boolean g, const fmi3ValueReference h[], size_t i, fmi3InstanceEnvironment j,
    fmi3LogMessageCallback k, fmi3IntermediateUpdateCallback l)
{ (void)a; (void)b; (void)c; (void)d; (void)e; (void)f; (void)g; (void)h; (void)i; (void)j; (void)k; (void)l;
  return make(); }
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean a, fmi3Float64 b, fmi3Float64 d,
    fmi3Boolean e, fmi3Float64 f) { (void)c; (void)a; (void)b; (void)d; (void)e; (void)f; return OK; }
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { (void)c; return OK; }
fmi3Status fmi3Terminate(fmi3Instance c) { (void)c; return OK; }
void fmi3FreeInstance(fmi3Instance c) { free(c); }
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[], size_t nv)
{ (void)nv; return set(c, vr, n, v); }
fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv)
{ (void)nv; return get(c, vr, n, v); }
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean a, fmi3Boolean *ev,
    fmi3Boolean *term, fmi3Boolean *early, fmi3Float64 *last)
{ (void)a; *ev = fmi3False; *term = fmi3False; *early = fmi3False; *last = t + h; return step(c, h); }
#else
fmi2Component fmi2Instantiate(fmi2String a, fmi2Type b, fmi2String c, fmi2String d,
    const fmi2CallbackFunctions *e, fmi2Boolean f, fmi2Boolean g)
{ (void)a; (void)b; (void)c; (void)d; (void)e; (void)f; (void)g; return make(); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real d, fmi2Boolean e, fmi2Real f)
{ (void)c; (void)a; (void)b; (void)d; (void)e; (void)f; return OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return OK; }
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{ return set(c, vr, n, v); }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{ return get(c, vr, n, v); }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean a)
{ (void)t; (void)a; return step(c, h); }
#endif
"""

_VARS = (("position", "input"), ("rate", "input"), ("valve", "input"),
         ("effort", "output"), ("p_a", "output"), ("p_b", "output"))


def _model_description(major: str) -> str:
    def start(c: str) -> str:
        return ' start="0"' if c == "input" else ""

    if major == "2":
        rows = "".join(
            f'<ScalarVariable name="{n}" valueReference="{i}" causality="{c}"><Real{start(c)}/></ScalarVariable>'
            for i, (n, c) in enumerate(_VARS))
        outputs = "".join(f'<Unknown index="{i + 1}"/>' for i, (_, c) in enumerate(_VARS) if c == "output")
        return ('<?xml version="1.0" encoding="UTF-8"?><fmiModelDescription fmiVersion="2.0" modelName="lag" '
                'guid="{lag-bench}"><CoSimulation modelIdentifier="lag" '
                'canHandleVariableCommunicationStepSize="true"/>'
                f"<ModelVariables>{rows}</ModelVariables><ModelStructure><Outputs>{outputs}</Outputs>"
                "</ModelStructure></fmiModelDescription>")
    rows = "".join(f'<Float64 name="{n}" valueReference="{i}" causality="{c}"{start(c)}/>'
                   for i, (n, c) in enumerate(_VARS))
    rows += '<Float64 name="time" valueReference="7" causality="independent" variability="continuous"/>'
    outputs = "".join(f'<Output valueReference="{i}"/>' for i, (_, c) in enumerate(_VARS) if c == "output")
    return ('<?xml version="1.0" encoding="UTF-8"?><fmiModelDescription fmiVersion="3.0" modelName="lag" '
            'instantiationToken="{lag-bench}"><CoSimulation modelIdentifier="lag" '
            'canHandleVariableCommunicationStepSize="true"/>'
            f"<ModelVariables>{rows}</ModelVariables><ModelStructure>{outputs}</ModelStructure>"
            "</fmiModelDescription>")


LAG_MAPPING = """
[fmu]
path = "{fmu}"
[inputs]
position = {{ variable = "position", unit = "rad" }}
rate = {{ variable = "rate", unit = "rad/s" }}
valve = {{ variable = "valve", unit = "1" }}
[outputs]
effort = {{ variable = "effort", unit = "N.m" }}
[outputs.pressures]
p_slew_a = {{ variable = "p_a", unit = "Pa" }}
p_slew_b = {{ variable = "p_b", unit = "Pa" }}
"""


def build_lag_fmus(directory: Path) -> dict[str, Path]:
    """The lag model as FMI 2.0 and FMI 3.0 co-simulation FMUs, with their mappings."""
    import fmpy

    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    source = directory / "lag.c"
    source.write_text(LAG_C)
    mappings = {}
    for major, platform, define in (("2", fmpy.platform, "-DBUILD_FMI2"), ("3", fmpy.platform_tuple, "-DBUILD_FMI3")):
        # fmpy binds every FMI 2.0 function when it loads the library: the ones
        # the model does not need are stubs (never called), in their own file.
        header = (headers / f"fmi{major}Functions.h").read_text()
        names = re.findall(rf"#define (fmi{major}\w+)\s+fmi{major}FullName", header)
        defined = set(re.findall(rf"\b(fmi{major}\w+)\(fmi", LAG_C)) | set(re.findall(rf" (fmi{major}\w+)\(", LAG_C))
        stubs = directory / f"stubs{major}.c"
        stubs.write_text("".join(f"int {n}(void) {{ return 3; }}\n" for n in names if n not in defined))
        library = directory / f"lag{major}.so"
        subprocess.run(["gcc", "-O2", "-shared", "-fPIC", define, f"-I{headers}", str(source), str(stubs),
                        "-o", str(library)], check=True, capture_output=True)
        fmu = directory / f"lag_fmi{major}.fmu"
        with zipfile.ZipFile(fmu, "w") as zf:
            zf.writestr("modelDescription.xml", _model_description(major))
            zf.write(library, f"binaries/{platform}/lag{fmpy.sharedLibraryExtension}")
        mapping = directory / f"lag_fmi{major}.toml"
        mapping.write_text(LAG_MAPPING.format(fmu=fmu.name))
        mappings[major] = mapping
    return mappings


def time_versions(repeats: int, steps: int = 20000) -> dict[tuple[str, str], list[float]]:
    """(FMI version, path) -> microseconds per exchange, one value per repeat."""
    from grabtwin.fmu_bridge import load_mapping

    results: dict[tuple[str, str], list[float]] = {}
    with tempfile.TemporaryDirectory(prefix="grabtwin-bench-") as tmp:
        mappings = build_lag_fmus(Path(tmp))
        calls = [(k * 2e-3, 2e-3, {"position": math.sin(1e-3 * k), "rate": math.cos(1e-3 * k),
                                   "valve": 0.5 * math.sin(3e-3 * k)}) for k in range(steps)]
        for _ in range(repeats):
            for major, path in mappings.items():
                mapping = load_mapping(path)
                for kind in ("compiled", "ctypes"):
                    kwargs = {"datasheet_values": {}, "step_size_s": 2e-3, "work_dir": tmp}
                    results.setdefault((major, kind), []).append(
                        time_exchanges(mapping, kwargs, calls, kind == "compiled"))
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--log", default="sample-01-slew90-L05")
    ap.add_argument("--backend", default="mujoco", choices=["pybullet", "mujoco"])
    ap.add_argument("--skip-replay", action="store_true", help="only the FMI 2.0 / 3.0 comparison")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    versions = time_versions(args.repeats)
    print(f"the same C model as an FMI 2.0 and an FMI 3.0 co-simulation FMU, 20000 exchanges, one core, "
          f"median of {args.repeats}")
    print("| FMI | exchange | us per exchange | min | max |")
    print("|---|---|---|---|---|")
    for (major, path), values in versions.items():
        print(f"| {major}.0 | {path} | {statistics.median(values):.2f} | {min(values):.2f} | {max(values):.2f} |")
    if args.skip_replay:
        return
    print()
    ds = load_datasheet(SAMPLES / f"{args.log}.toml")
    log = read_log(SAMPLES / f"{args.log}.csv")
    opened, calls = record_inputs(ds, log, args.backend)
    results = {(name, path): [] for name in opened for path in ("compiled", "ctypes")}
    for _ in range(args.repeats):
        for (name, path), values in results.items():
            mapping, kwargs = opened[name]
            values.append(time_exchanges(mapping, kwargs, calls[name], path == "compiled"))
    steps = len(next(iter(calls.values())))
    print(f"log {args.log}, inputs of a full replay on {args.backend} ({steps} exchanges per FMU), "
          f"one core, median of {args.repeats}")
    print("| FMU | exchange | us per exchange | min | max |")
    print("|---|---|---|---|---|")
    for (name, path), values in results.items():
        print(f"| {name} | {path} | {statistics.median(values):.2f} | {min(values):.2f} | {max(values):.2f} |")


if __name__ == "__main__":
    main()
