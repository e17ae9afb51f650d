# Parameters of a multirotor airframe's agent, trajectory correction and optimiser: the
# defaults, with the correction's lengths along a line halved for its speed.
# The format and every key: docs/profiles.md; a key left out keeps
# its default, an unknown one is refused. Pick another with --profile NAME|FILE.
profile: 1
kind: multirotor
agent:
  cost_method: dubins2d
  exact_pose: false
  endurance_margin_s: 60.0
  n_entry: 24
  cycle_period_s: 1.0
  state_period_s: 0.5
  plan_period_s: 10.0
  plan_sample_s: 10.0
  plan_horizon_s: 300.0
  plan_chord_tol_m: 2.0
  plan_fine_s: 0.5
  lock_lead_s: 5.0
  replan_lead_s: 0.0
  finish_tolerance_m: 10.0
  locate_ahead_m: 200.0
  lost_offset_m: null
  relocate_offset_m: null
  relocate_after_s: 4.0
  step_m: 5.0
  valuation_refresh_s: 2.0
  sequential_prices: true
  auction:
    gossip_period_s: 2.0
    claim_renew_s: 20.0
    claim_ttl_s: 60.0
    min_gain_s: 1.0
    takeover_after_s: 20.0
    grant_confirm_s: 120.0
  defer_to_sweeper: true
  sweep_reach_frac: 0.7
  sweep_transit: true
  sweeper_heard_s: 5.0
  contact_timeout_s: 5.0
  allow_relaunch: true
  relaunch_needs_approval: false
  approval_wait_s: 300.0
  courier: true
  courier_wait_s: 10.0
  courier_reach_frac: 0.8
  courier_loiter_s: 900.0
  rings:
    enabled: true
    min_uncovered_m: 40.0
    clearance_m: 10.0
    laps: 1.0
    deadline_slack: 0.0
    needed_past_deadline: false
    reach_tolerance_m: 10.0
    reach_wait_s: 300.0
  relayout:
    enabled: true
    angle_step_deg: 15.0
    unsafe_weight: 2.0
    min_gain_m: 300.0
    max_unsafe_ratio: 0.5
    sample_step_m: 10.0
  watchdog: true
  watchdog_slack: 0.25
  watchdog_margin_s: 300.0
  max_relaunches: 1
  max_orbit_reflies: 2
  endurance_guard: true
  safe_orbits: true
  orbit:
    extra_clearance_m: 2.0
    sensing_margin_m: 10.0
    n_radii: 12
    n_offsets: 12
    n_bearings: 48
  lost_after_s: 60.0
  lost_evidence_s: 15.0
  split_window_s: 3.0
  relay_plans: false
correction:
  max_horizon_steps: 6
  margin_m: 6.0
  tight_turn_margin_m: 4.0
  tight_turn_radii: 1.1
  tight_turn_window_m: 20.0
  check_horizon_s: 60.0
  neighbour_horizon_s: 45.0
  stand_on_react_s: 8.0
  stand_on_hold_s: 1.5
  neighbour_stale_s: 5.0
  sample_step_m: 5.0
  rejoin_step_m: 20.0
  max_candidates: 24
  rejoin_check_s: 20.0
  blocked_report_s: 60.0
  give_up_after_s: 90.0
  detour: true
  detour_extra_m: 2.0
  turn_radius_factor: 1.15
  detour_retry_s: 3.0
  detour_turn_in:
  - 0.6
  - 1.0
  - 1.6
  - 2.5
  detour_arc_deg: 60.0
  detour_tangent: true
  detour_rejoins:
  - 0
  - 5
  - 10
  skip_slack_m: 20.0  # a multirotor flies ~half a fixed wing's speed: the same seconds of line
  skip_growth_m_s: 2.5  # ... skipped per second of an optimiser episode
  maneuver_cut_step_m: 10.0
  maneuver_cut_max_m: 150.0  # ~15 s of line at 10-12 m/s, as 300 m is at 20 m/s
  maneuver_cut_tries: 120
  maneuver_cut_words: 3
  detour_skip_weight: 4.0
  turn_early: true
  neighbour_turn_early: true
  react_turn_radii: 1.0
  free_end_heading: true
  hold_fallback: true
  departure_check_s: 30.0
  rejoin_along_orbit: true
rhc:
  horizon_steps: 3
  dt_s: 1.5
  n_turn: 5
  n_pitch: 3
  chi_attract: 1.0
  chi_repulse: 1.0
  chi_smooth: 0.002
  k_attract: 1.0
  k_repulse: 1.0
  eps_attract_m: null
  eps_attract_frac: 1.0
  eps_attract_min_m: 30.0
  attract_scale_with_eps: true
  eps_repulse_m: null
  repulse_cutoff_sigmas: 3.0
  substeps: 3
  terminal_escape: true
  exhaustive_max_steps: 3
  beam_width: 128
  beam_retry: 4
  chi_give_way: 0.05
  chi_cpa: 1.0
  stand_on_repulsion: 0.0
  cpa_horizon_s: 40.0
  cpa_margin: 2.0
