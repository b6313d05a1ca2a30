"""Worker: one OpenSim 4.6 peer run in its own process (imports opensim, never casadi or our
package). Configured as described in the shared docs/peers.md.

    python bench/_opensim_worker.py job.json out.json

job["mode"]:
  "mocoinverse"          MocoInverse on a ModelProcessor of the model with, in order: external
                         loads, mtp welded (3D), ModOpAddResiduals(250, 50, 1),
                         ModOpIgnoreTendonCompliance (rigid), DeGrooteFregly2016 muscles,
                         ignore passive fiber force, active force-length width x1.5, implicit
                         tendon compliance for all muscles (compliant), function-based paths
                         (3D), ModOpAddReserves(1.0). 2D: an extra lumbar CoordinateActuator
                         (50 N m, control in [-1, 1]). Kinematics from a TableProcessor with
                         extra columns allowed; mesh interval job["mesh_interval"].
                         Timed: inverse.solve() (includes Moco's own set-up).
  "static_optimization"  AnalyzeTool + StaticOptimization (every frame, activation exponent 2,
                         muscle physiology on, model force set) on the processed model (same
                         operators as the rigid MocoInverse run; SO assumes rigid tendons).
                         Timed: tool.run().

OpenSim's log (opensim.log) goes into the folder of the output file, the caller's temporary
folder, never into the data's folder.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time

STARTED = time.perf_counter()


def _model_processor(osim, job: dict, rigid: bool):
    if job.get("lumbar_actuator"):
        model = osim.Model(job["model"])
        actuator = osim.CoordinateActuator(job["lumbar_actuator"])
        actuator.setName("lumbar_act")
        actuator.setOptimalForce(50.0)
        actuator.setMinControl(-1.0)
        actuator.setMaxControl(1.0)
        model.addForce(actuator)
        model.finalizeConnections()
        processor = osim.ModelProcessor(model)
    else:
        processor = osim.ModelProcessor(job["model"])
    if job.get("external_loads"):
        processor.append(osim.ModOpAddExternalLoads(job["external_loads"]))
    if job.get("weld_joints"):
        welds = osim.StdVectorString()
        for name in job["weld_joints"]:
            welds.append(name)
        processor.append(osim.ModOpReplaceJointsWithWelds(welds))
    processor.append(osim.ModOpAddResiduals(250.0, 50.0, 1.0))
    if rigid:
        processor.append(osim.ModOpIgnoreTendonCompliance())
    processor.append(osim.ModOpReplaceMusclesWithDeGrooteFregly2016())
    processor.append(osim.ModOpIgnorePassiveFiberForcesDGF())
    processor.append(osim.ModOpScaleActiveFiberForceCurveWidthDGF(1.5))
    if not rigid:
        processor.append(osim.ModOpUseImplicitTendonComplianceDynamicsDGF())
    if job.get("function_based_paths"):
        processor.append(osim.ModOpReplacePathsWithFunctionBasedPaths(
            job["function_based_paths"]))
    processor.append(osim.ModOpAddReserves(1.0))
    return processor


def _table_columns(table, suffix: str | None = None, strip_prefix: bool = True) -> dict:
    times = list(table.getIndependentColumn())
    columns = {}
    for label in table.getColumnLabels():
        if suffix is not None and not label.endswith(suffix):
            continue
        name = label
        if strip_prefix and label.startswith("/forceset/"):
            name = label[len("/forceset/"):]
            if suffix:
                name = name[: -len(suffix)]
        col = table.getDependentColumn(label)
        columns[name] = [float(col[i]) for i in range(col.size())]
    return {"time": [float(t) for t in times], "columns": columns}


def run_mocoinverse(osim, job: dict) -> dict:
    rigid = job["variant"] == "rigid"
    t0 = time.perf_counter()
    processor = _model_processor(osim, job, rigid)
    inverse = osim.MocoInverse()
    inverse.setName(job.get("name", "mocoinverse"))
    inverse.setModel(processor)
    inverse.setKinematics(osim.TableProcessor(job["kinematics"]))
    inverse.set_initial_time(job["t0"])
    inverse.set_final_time(job["t1"])
    inverse.set_mesh_interval(job["mesh_interval"])
    inverse.set_kinematics_allow_extra_columns(True)
    t_setup = time.perf_counter() - t0
    t1 = time.perf_counter()
    solution = inverse.solve()
    t_solve = time.perf_counter() - t1
    moco = solution.getMocoSolution()
    success = bool(moco.success())
    moco.unseal()
    out = {
        "ok": True,
        "success": success,
        "status": moco.getStatus(),
        "iterations": int(moco.getNumIterations()),
        "objective": float(moco.getObjective()),
        "solver_duration_s": float(moco.getSolverDuration()),
        "setup_s": t_setup,
        "solve_wall_s": t_solve,
        "num_times": int(moco.getNumTimes()),
    }
    states = moco.exportToStatesTable()
    out["activations"] = _table_columns(states, "/activation")
    return out


def run_static_optimization(osim, job: dict) -> dict:
    t0 = time.perf_counter()
    # external loads are given to the tool (not the model), so the processed model can be
    # printed and the tool built from a setup file, as the OpenSim GUI / command line would
    processor = _model_processor(osim, dict(job, external_loads=None), rigid=True)
    model = processor.process()
    model.initSystem()
    model_path = os.path.abspath("processed_model.osim")
    model.printToXML(model_path)
    results = os.path.abspath("so_results")
    os.makedirs(results, exist_ok=True)
    tool = osim.AnalyzeTool()
    tool.setName(job.get("name", "so"))
    tool.setModelFilename(model_path)
    tool.setCoordinatesFileName(job["kinematics"])
    tool.setExternalLoadsFileName(job["external_loads"])
    tool.setLowpassCutoffFrequency(job.get("lowpass_hz", -1.0))
    tool.setInitialTime(job["t0"])
    tool.setFinalTime(job["t1"])
    tool.setResultsDir(results)
    so = osim.StaticOptimization()
    so.setStartTime(job["t0"])
    so.setEndTime(job["t1"])
    so.setUseModelForceSet(True)
    so.setActivationExponent(2.0)
    so.setUseMusclePhysiology(True)
    so.setStepInterval(1)
    so.setConvergenceCriterion(1e-4)
    so.setMaxIterations(100)
    tool.getAnalysisSet().cloneAndAppend(so)
    setup = os.path.abspath("analyze_setup.xml")
    tool.printToXML(setup)
    t_model = time.perf_counter() - t0
    t1 = time.perf_counter()
    loaded = osim.AnalyzeTool(setup)  # loads the model, kinematics and external loads
    t_load = time.perf_counter() - t1
    t2 = time.perf_counter()
    ok = bool(loaded.run())
    t_run = time.perf_counter() - t2
    path = None
    for name in os.listdir(results):
        if name.endswith("_StaticOptimization_activation.sto"):
            path = os.path.join(results, name)
    out = {"ok": ok and path is not None, "model_s": t_model, "tool_load_s": t_load,
           "run_wall_s": t_run}
    if path is not None:
        table = osim.TimeSeriesTable(path)
        data = _table_columns(table, None)
        out["frames"] = len(data["time"])
        out["activations"] = data
    return out


def main() -> int:
    job_path, out_path = sys.argv[1], sys.argv[2]
    with open(job_path, encoding="utf-8") as handle:
        job = json.load(handle)
    t0 = time.perf_counter()
    import opensim as osim

    t_import = time.perf_counter() - t0
    # OpenSim opens opensim.log in the working folder of its first message, and AnalyzeTool
    # works from the data's folder while it loads: name the file, in the caller's folder
    osim.Logger.removeFileSink()
    osim.Logger.addFileSink(os.path.join(os.path.dirname(os.path.abspath(out_path)), "opensim.log"))
    if job["mode"] == "mocoinverse":
        out = run_mocoinverse(osim, job)
    elif job["mode"] == "static_optimization":
        out = run_static_optimization(osim, job)
    else:
        raise SystemExit(f"unknown mode {job['mode']!r}")
    out["import_s"] = t_import
    out["worker_wall_s"] = time.perf_counter() - STARTED
    out["maxrss_self_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out["opensim_version"] = osim.GetVersionAndDate()
    with open(out_path, "w", encoding="utf-8") as handle:
        json.dump(out, handle)
    return 0


if __name__ == "__main__":
    sys.exit(main())
