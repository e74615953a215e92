"""Software and processor in the loop: a sampled run whose generated controller step runs in the SIL
program or on an emulated microcontroller, against the generated robot (spec §11; ``--controller-on``).

An embedded team tests a controller in three steps before the robot: the model in the loop (the
Python sampled loop, :class:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop`), software in the loop
(the generated step against the simulated plant, in C: :mod:`usm_dyn.codegen.sil`) and processor in
the loop (the step on its processor, here a Cortex-M7 under QEMU: :mod:`usm_dyn.experiments.pil`).
All three give the same run to 1e-9 (tests/codegen/test_sil.py).
"""

from __future__ import annotations

from usm_dyn.controllers.loop.closed_loop import ClosedLoop
from usm_dyn.errors import ParameterError

#: Where a sampled run's controller may run (``--controller-on``): in this process (the Python
#: loop, or on the compiled backend the compiled sampled loop), in the SIL program (software in
#: the loop: the generated step against the generated robot, a C program of its own), or on the
#: emulated Cortex-M7 under QEMU against the robot simulated here (processor in the loop).
CONTROLLER_ON = ("host", "sil", "qemu")


def run_in_the_loop(loop: ClosedLoop, x0, t_final: float, where: str, dt_out: float, fixed_step=None, folder=None):
    """A sampled run of ``loop`` with its generated controller step in the SIL program
    (``where="sil"``) or on the emulated microcontroller (``"qemu"``, :mod:`usm_dyn.experiments.pil`),
    against the generated robot (:mod:`usm_dyn.codegen.sil`): the same result as the compiled
    sampled loop's, with ``meta["controller_on"]``.

    Args:
        loop: A motion loop with sampled control (thesis-motion).
        x0: The plant's initial state.
        t_final: Duration [s]; ``dt_out``: output spacing [s] (whole numbers of samples).
        where: ``sil`` or ``qemu``.
        fixed_step: The plant's fixed step [s] (default :attr:`ClosedLoop.sampled_fixed_step`).
        folder: Where the run's files stay (the SIL program's ``input.bin`` and ``run.csv``,
            :func:`~usm_dyn.codegen.sil.read_sil_csv`); default a temporary folder.
    """
    import contextlib
    import tempfile
    import time

    from usm_dyn.codegen.sil import SampledRun, cached_sil, program_run

    if where not in CONTROLLER_ON[1:]:
        raise ParameterError(f"controller_on: expected one of {list(CONTROLLER_ON)}, got {where!r}")
    if loop.control_rate is None:
        raise ParameterError(f"--controller-on {where}: a controller step runs at a rate: give --control-rate")
    fixed_step = loop.sampled_fixed_step if fixed_step is None else fixed_step
    run = SampledRun.of(loop, x0, t_final, fixed_step, dt_out)
    lib = cached_sil(run.step, getattr(loop.plant, "_cache_dir", None), progress=True)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() if folder is None else contextlib.nullcontext(folder) as tmp:
        if where == "sil":
            status, failed, rec = program_run(run, lib.folder / "sil", tmp)
        else:
            from usm_dyn.experiments.pil import pil_run

            status, failed, rec = pil_run(run, lib, tmp)
    wall = time.perf_counter() - start
    t, x, sig, nfev, failure = run.result(lib, status, failed, rec)
    stepping = {"sil": "SIL program (C)", "qemu": "processor in the loop (QEMU Cortex-M7)"}[where]
    result = loop.sampled_result(x0, t_final, fixed_step, dt_out, (t, x, sig, nfev, wall, failure), stepping)
    result.meta["controller_on"] = where
    return result
