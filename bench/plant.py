"""Plant FMU speed: µs per exchange (set 4 inputs + doStep 4 ms + get outputs), ns per RK4
sub-step in C, and the real-time factor of one plant.

Run: ``.venv/bin/python bench/plant.py`` (builds the FMU if needed). Targets on the project's
2-core machine: <= 5 µs per exchange, <= 300 ns per sub-step. Each figure is printed with how
it was measured; timings are the best of several repeats (least disturbed by other load).
"""

from __future__ import annotations

import ctypes
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from quadcosim.fmu.build import CFLAGS, HERE, ensure_fmu

M, G, B = 0.53, 9.81, 3.13e-5
HOVER = math.sqrt(M * G / (4 * B))
H = 0.004
OUTPUTS = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r", "qw", "qx", "qy", "qz",
           "acc_x", "acc_y", "acc_z", "omega_1", "omega_2", "omega_3", "omega_4")

HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <string.h>
#include <time.h>
#include "quadrotor.h"
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
int main(void) {
    QuadParams p; QuadConst c; QuadState s; QuadInputs u;
    memset(&p, 0, sizeof p); memset(&u, 0, sizeof u);
    p.m = 0.53; p.Ixx = p.Iyy = 6.228e-3; p.Izz = 1.121e-2; p.l = 0.232; p.b = 3.13e-5; p.d = 7.5e-7;
    p.Jr = 6.01e-5; p.g = 9.81; p.tau_motor = 0.0125; p.omega_max = 600; p.rho = 1.293;
    p.Cx = p.Cy = p.Cz = 1.32; p.Ac = 0.005; p.Az = 0.2877; p.rotor_radius = 0.15;
    p.rotor_solidity = 0.1672; p.blade_pitch = 0.2618; p.blade_twist = 0.045; p.blade_lift_slope = 5.7;
    p.blade_cd = 0.052; p.hub_height = 0.058; p.z0 = -10; p.omega0 = %(hover)r; p.dt_internal = 1e-3;
    quad_prepare(&p, &c); quad_initial_state(&p, &s);
    for (int j = 0; j < 4; j++) u.omega_cmd[j] = %(hover)r * (1 + 0.01 * j);
    u.wind[0] = 1.0;
    const long n = 2000000; double best = 1e9;
    for (int rep = 0; rep < 5; rep++) {
        quad_initial_state(&p, &s);
        double t0 = now();
        for (long k = 0; k < n; k++) quad_rk4_step(&p, &c, &u, &s, 1e-4);
        double dt = (now() - t0) / n;
        if (dt < best) best = dt;
    }
    printf("%%.1f %%.6g\n", best * 1e9, s.y[2]);
    return 0;
}
"""


def best_of(fn, repeats: int = 5) -> float:
    return min(fn() for _ in range(repeats))


def c_substep_ns() -> float:
    with tempfile.TemporaryDirectory() as tmp:
        src, exe = Path(tmp) / "harness.c", Path(tmp) / "harness"
        src.write_text(HARNESS % {"hover": HOVER})
        flags = [f for f in CFLAGS if f not in ("-shared", "-fPIC", "-fvisibility=hidden")]
        subprocess.run(["gcc", *flags, f"-I{HERE}", str(src), str(HERE / "quadrotor.c"), "-o", str(exe), "-lm"],
                       check=True)
        out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()
    return float(out[0])


def main() -> int:
    fmu = ensure_fmu()
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    with tempfile.TemporaryDirectory() as unzip:
        extract(str(fmu), unzip)
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="Quadrotor", instanceName="bench")
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.setReal([vr["z0"], vr["omega0"]], [-1000.0, HOVER])
        slave.exitInitializationMode()
        in_vrs = [vr[f"omega_cmd_{j}"] for j in range(1, 5)]
        out_vrs = [vr[n] for n in OUTPUTS]
        cmds = [HOVER] * 4
        state = {"t": 0.0}

        def fmpy_exchanges(n: int = 20000) -> float:
            t0 = time.perf_counter()
            t = state["t"]
            for _ in range(n):
                slave.setReal(in_vrs, cmds)
                slave.doStep(t, H)
                t += H
                slave.getReal(out_vrs)
            state["t"] = t
            return (time.perf_counter() - t0) / n

        # thin layer: raw ctypes calls into the same binary with preallocated arrays
        lib = slave.dll
        set_real, do_step, get_real = lib.fmi2SetReal, lib.fmi2DoStep, lib.fmi2GetReal
        c_vr_in = (ctypes.c_uint * 4)(*in_vrs)
        c_val_in = (ctypes.c_double * 4)(*cmds)
        c_vr_out = (ctypes.c_uint * len(out_vrs))(*out_vrs)
        c_val_out = (ctypes.c_double * len(out_vrs))()
        set_real.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p]
        get_real.argtypes = set_real.argtypes
        do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        comp = slave.component

        def thin_exchanges(n: int = 50000) -> float:
            t0 = time.perf_counter()
            t = state["t"]
            for _ in range(n):
                set_real(comp, c_vr_in, 4, c_val_in)
                if do_step(comp, t, H, 1) != 0:
                    raise RuntimeError("fmi2DoStep failed")
                t += H
                get_real(comp, c_vr_out, len(out_vrs), c_val_out)
            state["t"] = t
            return (time.perf_counter() - t0) / n

        def long_step(seconds: float = 20.0) -> float:
            t0 = time.perf_counter()
            if do_step(comp, state["t"], seconds, 1) != 0:
                raise RuntimeError("fmi2DoStep failed")
            state["t"] += seconds
            return (time.perf_counter() - t0) / (seconds / 1e-3)

        us_fmpy = best_of(fmpy_exchanges) * 1e6
        us_thin = best_of(thin_exchanges) * 1e6
        ns_long = best_of(long_step) * 1e9
        rtf = H / (us_thin * 1e-6)
        slave.terminate()
        slave.freeInstance()
    ns_c = c_substep_ns()

    print(f"exchange via fmpy FMU2Slave.setReal/doStep/getReal: {us_fmpy:.2f} us "
          "(4 rotor inputs set, one 4 ms doStep = 4 RK4 sub-steps, 23 Real outputs read; best of 5 x 20000)")
    print(f"exchange via thin ctypes layer (same binary, preallocated arrays): {us_thin:.2f} us "
          f"(target <= 5 us; best of 5 x 50000)")
    print(f"RK4 sub-step in C, harness calling quad_rk4_step: {ns_c:.0f} ns "
          "(target <= 300 ns; gcc -O2, best of 5 x 2e6 sub-steps)")
    print(f"RK4 sub-step via one fmi2DoStep of 20 s / dt_internal 1 ms: {ns_long:.0f} ns "
          "(includes ground-contact checks; best of 5)")
    print(f"real-time factor of one plant at 250 Hz through the thin layer: {rtf:.0f}x "
          "(4 ms of simulated time per exchange / wall time per exchange)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
