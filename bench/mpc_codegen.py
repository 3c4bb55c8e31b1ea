"""C code generation of the MPC's QP (optional): the same functions, compiled with gcc.

``generate`` writes one C file holding the three functions a tick calls (the condensed
matrices, the DAQP conic, the prediction with its bound check), with no Python or CasADi
runtime needed: a microcontroller-class target compiles it with DAQP's C sources. Here it is
built as a shared library against the DAQP static library shipped in the CasADi wheel and
loaded back with ``casadi.external`` so the tests can check it gives the same answers.
This module writes files and runs a compiler: it is a build tool, not part of the tick.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import casadi as ca

from mpc.qp import ThrusterQp

CASADI_DIR = Path(ca.__file__).resolve().parent
NAME = "nwps_mpc"


def generate(qp: ThrusterQp, directory: Path) -> Path:
    """Write <directory>/nwps_mpc.c (and its header); returns the C file."""
    if qp.settings.solver != "daqp":
        raise ValueError(f"codegen: supported for solver 'daqp', got {qp.settings.solver!r}")
    directory.mkdir(parents=True, exist_ok=True)
    generator = ca.CodeGenerator(f"{NAME}.c", {"with_header": True})
    for function in (qp.matrices, qp.conic, qp.predicted):
        generator.add(function)
    generator.generate(f"{directory}/")
    return directory / f"{NAME}.c"


def build(source: Path) -> Path:
    """Compile the generated C into a shared library next to it (gcc -O2)."""
    library = source.with_suffix(".so")
    include = CASADI_DIR / "include"
    command = [
        "gcc", "-O2", "-shared", "-fPIC", str(source), "-o", str(library),
        f"-I{include}", str(CASADI_DIR / "libdaqpstat.a"), "-lm",
    ]  # fmt: skip
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"codegen: gcc failed: {result.stderr.strip().splitlines()[-1]}")
    return library


class CompiledQp(ThrusterQp):
    """ThrusterQp whose three per-tick functions come from the compiled library.

    Compiled code reports no solver status: a solution counts as a success when it satisfies
    the hard bounds (the check every solution goes through anyway)."""

    def __init__(self, qp: ThrusterQp, library: Path):
        self.__dict__.update(qp.__dict__)
        self.matrices = ca.external(qp.matrices.name(), str(library))
        self.conic = ca.external(qp.conic.name(), str(library))
        self.predicted = ca.external(qp.predicted.name(), str(library))

    def _solver_report(self) -> tuple[bool, str]:
        return True, ""
