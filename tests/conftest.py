"""Test session set-up, and the tiers.

The tiers (markers registered in ``pyproject.toml``):

- fast (no marker): what plain ``pytest`` runs;
- ``slow``: long simulations, sweeps over processes, tuning, many compilations;
- ``browser``: the replay page in real headless Chromium;
- ``docs``: the documentation site (``mkdocs build --strict`` and the runnable blocks).

``pytest`` runs the fast tier only (``-m "not slow and not browser and not docs"`` in the
configuration); ``pytest -m "slow or browser or docs"`` runs the rest, ``pytest -m ""`` all.
``.ci/run`` runs every tier and sets ``SLUNG_TEST_NO_SKIP=1``: then a skipped test fails the run
(a missing Chromium, ffmpeg or mkdocs cannot make it green), except a skip whose reason starts
with ``HOST_SKIP`` (a property of the machine, not of the install, such as an XLA build without
YNNPACK fusions).

The tests run with slung's default XLA options, as users get them (``SLUNG_XLA_DEFAULTS`` is left
as the caller set it), established before collection.
"""

import os

import pytest

HOST_SKIP = "not on this host:"

os.environ.setdefault("MPLBACKEND", "Agg")
# slung's compilation cache goes to a directory of this test session, never the user's own; the
# processes the tests start share it
if not os.environ.get("SLUNG_TEST_CACHE_HOME"):
    import atexit
    import shutil
    import tempfile

    os.environ["SLUNG_TEST_CACHE_HOME"] = tempfile.mkdtemp(prefix="slung-test-cache-")
    atexit.register(shutil.rmtree, os.environ["SLUNG_TEST_CACHE_HOME"], True)
os.environ["XDG_CACHE_HOME"] = os.environ["SLUNG_TEST_CACHE_HOME"]

import jax  # noqa: E402

from slung import _jaxsetup  # noqa: E402

# Before any test module makes a jax array (collection does): this process compiles with slung's
# XLA options as a user's `slung` command and its sweep workers do, so a table computed here and
# one computed in a subprocess agree bit for bit. test_sweep.py checks the other case, a process
# whose jax started before slung, in a subprocess of its own.
_jaxsetup.establish()
jax.config.update("jax_enable_x64", True)


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """After each test module, drop the programs this process compiled for it (jax's caches and
    slung's in-process ones). A tier runs in one process; every live XLA:CPU executable holds
    memory mappings (about 260 for a run's chunk program), and a tier that kept them all passed
    the kernel's limit of 65530 mappings per process, where the next compile crashed. Later
    modules still find their programs in the compilation caches on disk."""
    yield
    import gc

    from slung.sim import _program
    from slung.sweep import _execute

    _program._PROGRAMS.clear()
    _execute._PROGRAMS.clear()
    jax.clear_caches()
    gc.collect()


#: ``SLUNG_TEST_COMPILE_LOG=FILE`` appends one JSON line per test to FILE: the seconds this process
#: spent in XLA compilation during the test (jax's backend compile, a read from jax's persistent
#: cache included), and jax's persistent cache hits and misses. Compilations in processes a test
#: starts (sweep workers, ``slung`` commands, the gallery's runs) are not counted; a program slung
#: loads from its own cache on disk (slung._program_cache) compiles nothing and counts nothing.
_COMPILE_LOG = os.environ.get("SLUNG_TEST_COMPILE_LOG", "").strip()
_compiled_now = {"compile_s": 0.0, "cache_hits": 0, "cache_misses": 0}
if _COMPILE_LOG:
    from jax import monitoring

    def _on_duration(event, duration, **_):
        if event == "/jax/core/compile/backend_compile_duration":
            _compiled_now["compile_s"] += duration

    def _on_event(event, **_):
        for name in ("cache_hits", "cache_misses"):
            if event == f"/jax/compilation_cache/{name}":
                _compiled_now[name] += 1

    monitoring.register_event_duration_secs_listener(_on_duration)
    monitoring.register_event_listener(_on_event)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """With ``SLUNG_TEST_COMPILE_LOG``, the test's compilation seconds and cache hits (see above)."""
    if not _COMPILE_LOG:
        yield
        return
    import json
    import time

    _compiled_now.update(compile_s=0.0, cache_hits=0, cache_misses=0)
    t0 = time.perf_counter()
    yield
    line = {"test": item.nodeid, "wall_s": round(time.perf_counter() - t0, 2), **_compiled_now,
            "worker": os.environ.get("PYTEST_XDIST_WORKER", "main")}
    line["compile_s"] = round(line["compile_s"], 2)
    with open(_COMPILE_LOG, "a") as f:
        f.write(json.dumps(line) + "\n")


def _no_skip():
    return os.environ.get("SLUNG_TEST_NO_SKIP", "").strip().lower() in ("1", "true", "yes", "on")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """With SLUNG_TEST_NO_SKIP=1, a skipped test is reported as failed (with its reason)."""
    outcome = yield
    rep = outcome.get_result()
    if _no_skip() and rep.skipped and not hasattr(rep, "wasxfail"):
        reason = str(rep.longrepr[2]) if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
        if HOST_SKIP not in reason:
            rep.outcome = "failed"
            rep.longrepr = f"skipped, but SLUNG_TEST_NO_SKIP=1 promises every tier: {reason}"


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    """With SLUNG_TEST_NO_SKIP=1, a module skipped at import (importorskip) fails the collection."""
    outcome = yield
    rep = outcome.get_result()
    if _no_skip() and rep.skipped:
        reason = str(rep.longrepr[2]) if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
        if HOST_SKIP not in reason:
            rep.outcome = "failed"
            rep.longrepr = f"{collector.nodeid} skipped, but SLUNG_TEST_NO_SKIP=1 promises every tier: {reason}"


DOCS_MODULES = ("test_docs.py",)  # the documentation site: mkdocs and the pages' runnable blocks

#: Tests moved to the slow tier because each took 3.6 s or more in the fast tier on this project's
#: 2-core machine (2026-12-18, ``pytest --durations=80``): together 1116 of its 1292 s. Every
#: parametrisation of a listed test moves with it. They run in ``.ci/run``'s second step.
SLOW_TESTS = frozenset({
    "test_api_boundary.py::test_simulate_out_is_exclusive_unless_overwrite",
    "test_certify.py::test_sdp_paper_lmi_matches_fast_path",
    "test_cli_config.py::test_divergence_returns_status_and_time",
    "test_cli_config.py::test_run_writes_outputs_and_reruns_from_config",
    "test_control.py::test_controller_derivatives_match_finite_differences",
    "test_control.py::test_spiral_closed_form_derivatives_match_forward_mode",
    "test_dynamics.py::test_energy_conserved_taut_no_drive",
    "test_dynamics.py::test_hover_tensions_equal_statics",
    "test_dynamics.py::test_rk4_fourth_order_in_taut_phase",
    "test_dynamics.py::test_taut_event_is_located_in_time_and_inelastic",
    "test_export.py::test_mat_round_trip_with_units",
    "test_figures_honest.py::test_vector_formats",
    "test_figures_honest.py::test_worker_draws_the_same_marks",
    "test_fuzz_inputs.py::test_fuzz_real_world_sections_end_in_a_contract_outcome",
    "test_fuzz_inputs.py::test_fuzz_sweep_specs_end_in_a_contract_outcome",
    "test_fuzz_rundir.py::test_fuzz_malformed_run_directories_end_in_a_contract_outcome",
    "test_geometric.py::test_e_R_is_sin_theta_times_the_axis",
    "test_geometric.py::test_geometric_hover_holds_the_closed_form_equilibrium",
    "test_geometric.py::test_so3_attitude_law_swaps_into_the_paper_controller",
    "test_geometric.py::test_so3_law_tracks_a_moving_attitude_exactly_with_its_feed_forward",
    "test_handover.py::test_constrained_allocation_hands_an_agent_over_continuously",
    "test_handover.py::test_ring_failure_default_handover_holds_and_no_demand_jumps",
    "test_hardening_io.py::test_hostile_names_descriptions_and_directory_names_run_no_script",
    "test_hardware_gains.py::test_anti_windup_clamps_every_integral_in_both_forms_of_the_controller",
    "test_hardware_gains.py::test_printed_gains_still_fail_and_the_hardware_gains_fly",
    "test_lanes.py::test_a_users_cable_model_runs_batched_under_vmap",
    "test_lanes.py::test_batched_programs_run_the_controller_lane_last_unless_agents_can_fail",
    "test_lanes.py::test_batched_programs_run_the_plant_lane_last_and_single_runs_do_not",
    "test_lanes.py::test_lane_last_step_equals_the_vmapped_step",
    "test_load.py::test_cli_figure_format_svg_of_a_failed_run",
    "test_load.py::test_loaded_result_saves_a_copy_with_vector_figures",
    "test_min_thrust_start.py::test_ring_12_flies_with_min_thrust_and_keeps_its_separation",
    "test_plotting.py::test_run_that_stopped_early",
    "test_plotting.py::test_save_figures_writes_six_pngs",
    "test_plugins.py::test_batch_lanes_are_independent",
    "test_plugins.py::test_log_every_keeps_rows_and_metrics_use_every_step",
    "test_plugins.py::test_registered_allocation_is_a_valid_config_name",
    "test_plugins.py::test_registered_controller_is_selected_by_name",
    "test_plugins.py::test_swap_one_layer_alone",
    "test_plugins.py::test_user_controller_plain_function_hovers",
    "test_presets.py::test_crazyflie_trio_description_tells_the_truth",
    "test_qp_allocation.py::test_derivatives_match_central_differences_at_an_active_set",
    "test_qp_allocation.py::test_dual_active_set_on_degenerate_and_infeasible_problems",
    "test_qp_allocation.py::test_infeasible_team_gets_flagged_least_violation_split",
    "test_qp_allocation.py::test_qp_is_min_norm_when_no_constraint_binds",
    "test_qp_allocation.py::test_sum_equals_F_for_every_allocation",
    "test_qp_allocation.py::test_vmapped_solve_matches_single_solves_and_runs_twice",
    "test_readme.py::test_readme_example_runs",
    "test_safety.py::test_name_set_on_the_command_line_and_in_a_written_config",
    "test_shared_chunk.py::test_runs_of_different_durations_share_one_program_bit_for_bit",
    "test_speed_paths.py::test_a_corrupt_jax_cache_entry_is_removed_and_written_again",
    "test_speed_paths.py::test_an_entry_point_sets_the_option_in_a_fresh_process_and_keeps_a_users_value",
    "test_speed_paths.py::test_lean_rows_drop_only_the_controllers_signals",
    "test_speed_paths.py::test_no_cache_flag_second_run_and_a_corrupt_entry",
    "test_speed_paths.py::test_one_piece_run_hands_back_rows_without_a_copy_and_equal_to_two_pieces",
    "test_speed_paths.py::test_streamed_parquet_without_pandas",
    "test_status.py::test_event_limit_is_detected_in_the_plant_step",
    "test_status.py::test_lcp_failure_is_a_status_with_its_time",
    "test_sweep.py::test_a_shared_reference_moves_results_by_rounding_only_and_is_refused_when_they_differ",
    "test_sweep.py::test_batch_of_one_equals_simulate",
    "test_sweep.py::test_programs_split_on_static_choices_and_are_shared_across_data",
    "test_sweep_hardening.py::test_unusable_scheduler_fails_before_the_marker_is_written",
    "test_turbulence.py::test_simulated_turbulence_intensity_against_mean_wind",
    "test_world.py::test_falling_bodies_reach_their_drag_terminal_velocities",
    "test_world.py::test_measurement_noise_statistics",
    "test_world.py::test_neutral_effects_match_the_plain_run",
    "test_world.py::test_release_zero_tension_and_momentum_continuity",
    "test_world.py::test_seeded_runs_repeat_and_a_batch_over_seeds_matches_single_runs",
    "test_world.py::test_turbulence_sample_sigma_within_5_percent",
})


#: Modules whose tests ``--dist loadgroup`` may hand to different processes one by one: their tests
#: share no module fixture (tests that share a run say so with an ``xdist_group`` mark of their own).
#: Every other module is one unit of work, run in one process in file order, as its module fixtures
#: and its order-dependent tests (the documentation's runnable blocks) need.
SPLIT_MODULES = ("test_examples.py", "test_qp_allocation.py")

#: The longest units of work of the slow, browser and docs tiers, longest first, from the last clean
#: CI log (2026-12-25, ``--durations=50``; seconds with two processes) and, for the units this
#: ordering changed, from one-process runs of their files on the same 2-core machine at load average
#: 5 to 7 (about 2.3 times the CI log's seconds): the robustness sweep with the paper's spec beside it
#: (641 s there: 471, 165 and 5; in CI 181 and 110 s apart), the runnable blocks of test_docs.py, the
#: module test_sweep.py (its five longest tests 159 s in CI), the reverse-mode oracles (329 s there,
#: 739 s before they shared their programs; 370 s in CI), the mkdocs build (112 s in CI), the two wind
#: studies (197 and 149 s there), the cvxpy oracle (59 s in CI) and the ring of 12 in closed loop (45 s).
#: ``--dist loadgroup --no-loadscope-reorder`` hands units out in collection order, so these start
#: first and the short ones fill in around them (longest processing time first): no long unit is left
#: to run alone at the end while the other process idles.
LONG_UNITS = (
    "robustness-sweep",
    "test_docs.py",
    "test_sweep.py",
    "test_grad_reverse.py",
    "mkdocs-build",
    "test_speed_paths.py",
    "test_examples.py::test_sweep_spec_runs_at_reduced_size[wind_study_qp.toml]",
    "test_examples.py::test_sweep_spec_runs_at_reduced_size[wind_study.toml]",
    "test_rigid_wrench_qp.py",
    "test_qp_allocation.py::test_qp_and_min_thrust_match_cvxpy_clarabel_on_1000_random_instances",
    "test_world.py",
    "test_qp_allocation.py::test_closed_loop_ring_12_keeps_tension_bounds_and_separation",
)


def _unit(item) -> str:
    """The unit of work of ``--dist loadgroup`` that an item belongs to (its ``xdist_group``)."""
    mark = item.get_closest_marker("xdist_group")
    if mark is not None:
        return str(mark.args[0] if mark.args else mark.kwargs.get("name"))
    if item.path.name in SPLIT_MODULES:
        return f"{item.path.name}::{item.name}"
    return item.path.name


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Tier markers for whole modules (before ``-m`` deselects); under ``--dist loadgroup`` each
    item's unit of work (an ``xdist_group``), the longest units first."""
    for item in items:
        if item.path.name in DOCS_MODULES:
            item.add_marker(pytest.mark.docs)
        if f"{item.path.name}::{getattr(item, 'originalname', item.name)}" in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
    # an xdist worker runs with dist "no" and loadgroup set (xdist.remote)
    if not (getattr(config.option, "loadgroup", False) or getattr(config.option, "dist", "no") == "loadgroup"):
        return
    for item in items:
        if item.get_closest_marker("xdist_group") is None and item.path.name not in SPLIT_MODULES:
            item.add_marker(pytest.mark.xdist_group(item.path.name))
    rank = {unit: i for i, unit in enumerate(LONG_UNITS)}
    items.sort(key=lambda item: rank.get(_unit(item), len(rank)))  # stable: file order otherwise
