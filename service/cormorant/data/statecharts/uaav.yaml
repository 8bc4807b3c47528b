# Cormorant statechart, profile `uaav` (seed 000): the station clamps a UAAV that lands on it.
# Loaded at run time by sismic (see docs/statecharts.md). Guards and actions are calls into
# cormorant.charts.uaav.UaavLogic; guards are named after the paper's conditions. Timeouts are
# named events that the service's clock emits (start_timer / cancel_timer), never the library's.
# sensor_stale / sensor_fresh (event.stream names the stream) come from the service's freshness
# deadlines. While locked, only an operator, the vehicle's release intent, a static load or
# T_v of processed frames without the gear open the clamp: a stale input, a lost driver, a clamp
# fault or a slow station hold the vehicle and raise the alarm. A (re)started service commands
# nothing until it has heard the clamp: jaws that are not open mean a vehicle may be held, so it
# resumes the hold (starting -> locked) rather than opening them.
statechart:
  name: uaav
  description: |
    Landing on the clamp platform: watch the touchdown zone, confirm with vision AND touch,
    close gradually to the computed constriction while nothing else lies in the jaws' sweep,
    hold, release on the vehicle's intent; after a release, a new touchdown needs the gear to
    have left the zone (or a fresh contact).
  root state:
    name: station
    initial: operating
    states:
      - name: operating
        initial: starting
        transitions:
          - event: driver_lost
            target: emergency
            action: declare_emergency('driver liveliness lost')
          - event: static_load
            target: emergency
            action: declare_emergency('static load without fluctuations')
          - event: clamp_fault
            target: emergency
            action: declare_emergency('clamp fault')
          - event: op_estop
            target: emergency
            action: declare_emergency('operator e-stop')
        states:
          - name: starting
            # the service has just started (or restarted): nothing is commanded before the
            # clamp's status is heard
            transitions:
              - event: clamp_heard
                guard: clamp_closed()
                target: locked
                action: resume_hold()
              - event: clamp_heard
                guard: not clamp_closed()
                target: approach
          - name: approach
            on entry: |
              begin_trial()
              ensure_open()
            transitions:
              - event: gear
                guard: >-
                  gear_in_touchdown_zone() and clamp_feasible() and inputs_fresh()
                  and zone_left_since_release() and not (tactile_confirms() and sweep_clear())
                target: docking
              # the contact came first (vision is the slower of the two): the result that sees
              # the gear in the zone confirms both, and the jaws close on it
              - event: gear
                guard: >-
                  zone_left_since_release() and inputs_fresh() and vision_and_tactile_confirm()
                  and sweep_clear()
                target: clamping
                action: |
                  plan_closure()
                  vision_and_tactile_confirm()
              - event: gear
                guard: gear_in_touchdown_zone() and not clamp_feasible() and zone_left_since_release()
                action: refuse_infeasible()
              - event: contact
                guard: not vision_confirms()
                action: refuse('contact without the gear seen in the touchdown zone')
              - event: op_open
                action: ensure_open()
              - event: op_start
                action: note('watching the touchdown zone')
              - event: op_clamp_test
                guard: platform_empty()
                target: clamp_test
              - event: op_clamp_test
                guard: not platform_empty()
                action: refuse(why_not_empty())
          - name: visual_servo
            # the uaav station does not steer the vehicle; kept so both profiles share the states
          - name: docking
            initial: touchdown
            states:
              - name: advance
                # the uaav lands by itself; kept so both profiles share the states
              - name: touchdown
                on entry: |
                  plan_closure()
                  start_timer('touchdown_timeout', 'touchdown_timeout_s')
                on exit: cancel_timer('touchdown_timeout')
                transitions:
                  - event: contact
                    guard: inputs_fresh() and vision_and_tactile_confirm() and sweep_clear()
                    target: clamping
                  - event: contact
                    guard: inputs_fresh() and vision_and_tactile_confirm() and not sweep_clear()
                    action: refuse(why_blocked())
                  - event: gear
                    guard: inputs_fresh() and vision_and_tactile_confirm() and sweep_clear()
                    target: clamping
                  - event: gear
                    guard: inputs_fresh() and vision_and_tactile_confirm() and not sweep_clear()
                    action: refuse(why_blocked())
                  - event: gear
                    guard: not clamp_feasible()
                    target: approach
                    action: refuse_infeasible()
                  - event: op_close
                    guard: inputs_fresh() and vision_and_tactile_confirm() and sweep_clear()
                    target: clamping
                  - event: op_close
                    guard: inputs_fresh() and vision_and_tactile_confirm() and not sweep_clear()
                    action: refuse(why_blocked())
                  - event: op_close
                    guard: not (inputs_fresh() and vision_and_tactile_confirm())
                    action: refuse(why_not_confirmed())
                  - event: op_open
                    action: ensure_open()
                  - event: touchdown_timeout
                    target: approach
                    action: note('no contact in the touchdown zone')
                  - event: sensor_stale
                    target: approach
                    action: note(event.stream + ' stale, back to approach (no clamp)')
              - name: clamping
                on entry: |
                  close_fast()
                  start_timer('clamp_timeout', 'clamp_timeout_s')
                on exit: cancel_timer('clamp_timeout')
                transitions:
                  - event: gear
                    guard: obstruction_seen()
                    target: touchdown
                    action: stop_clamp(why_blocked())
                  - event: clamp_reached
                    guard: in_fast_phase()
                    action: close_gradually()
                  - event: clamp_reached
                    guard: not in_fast_phase()
                    target: locked
                    action: note('closed to the computed constriction')
                  - event: clamp_load
                    target: locked
                    action: stop_clamp('load rise, holding')
                  - event: clamp_timeout
                    guard: stream_fresh('clamp')
                    target: emergency
                    action: declare_emergency('clamp did not close in time')
                  - event: clamp_timeout
                    guard: not stream_fresh('clamp')
                    action: hold_closing()
                  - event: op_stop
                    target: touchdown
                    action: stop_clamp('operator stop')
                  - event: op_open
                    target: release
                    action: operator_release()
                  - event: op_abort
                    target: release
                    action: operator_release()
          - name: locked
            on entry: |
              take_baseline()
              start_timer('vision_timeout', 'vision_lost_s')
              hold_stale_inputs()
            on exit: cancel_timer('vision_timeout')
            transitions:
              - event: gear
                action: start_timer('vision_timeout', 'vision_lost_s')
              - event: vision_timeout
                guard: vision_negative()
                target: emergency
                action: declare_emergency('vision lost while locked (processed frames show no gear for T_v)')
              - event: vision_timeout
                guard: not vision_negative()
                action: hold_vision()
              - event: sensor_stale
                action: hold_stale(event.stream)
              - event: driver_lost
                action: hold_lost()
              - event: clamp_fault
                action: hold_fault()
              - event: release_intent
                target: release
                action: note_release_intent()
              - event: op_release
                target: release
                action: operator_release()
              - event: op_open
                target: release
                action: operator_release()
              - event: op_abort
                target: release
                action: operator_release()
          - name: release
            initial: opening
            states:
              - name: opening
                on entry: |
                  open_fast()
                  start_timer('open_timeout', 'open_timeout_s')
                on exit: cancel_timer('open_timeout')
                transitions:
                  - event: detached
                    action: note_detached()
                  - event: clamp_opened
                    guard: detached_seen()
                    target: approach
                    action: |
                      await_departure()
                      end_trial()
                  - event: clamp_opened
                    guard: not detached_seen()
                    target: detaching
                  - event: open_timeout
                    target: emergency
                    action: declare_emergency('clamp did not open in time')
                  - event: op_open
                    action: note('already opening')
              - name: detaching
                on entry: start_timer('detach_timeout', 'detach_timeout_s')
                on exit: cancel_timer('detach_timeout')
                transitions:
                  - event: detached
                    target: approach
                    action: |
                      note_detached()
                      await_departure()
                      end_trial()
                  - event: detach_timeout
                    target: approach
                    action: |
                      await_departure()
                      end_trial('open_no_detach')
                  - event: op_open
                    action: ensure_open()
          - name: clamp_test
            # the pre-trial check an operator asks for: the empty clamp closes to its closed
            # limit and opens again; anything on the platform stops it and opens the jaws
            initial: test_closing
            on exit: cancel_timer('test_timeout')
            transitions:
              - event: test_timeout
                target: approach
                action: refuse('clamp test - the clamp did not reach its limit in time')
              - event: op_abort
                target: approach
                action: note('clamp test stopped by the operator')
              - event: op_open
                target: approach
                action: note('clamp test stopped by the operator')
            states:
              - name: test_closing
                on entry: |
                  start_timer('test_timeout', 'clamp_timeout_s')
                  close_for_test()
                transitions:
                  - event: clamp_reached
                    target: test_opening
                    action: note('clamp test - closed limit reached')
                  - event: clamp_load
                    target: test_opening
                    action: refuse('clamp test - load on the jaws, opening')
                  - event: contact
                    target: test_opening
                    action: refuse('clamp test - contact on the platform, opening')
              - name: test_opening
                on entry: |
                  start_timer('test_timeout', 'open_timeout_s')
                  open_after_test()
                transitions:
                  - event: clamp_opened
                    target: approach
                    action: note('clamp test - open limit reached')
      - name: emergency
        on entry: safe_state()
        transitions:
          - event: driver_lost
            action: declare_emergency('driver liveliness lost')
          - event: static_load
            action: declare_emergency('static load')
          - event: clamp_fault
            action: declare_emergency('clamp fault')
          - event: op_estop
            action: declare_emergency('operator e-stop')
          - event: op_open
            action: ensure_open()
          - event: op_reset
            guard: reset_allowed()
            target: approach
            action: note('operator reset')
          - event: op_reset
            guard: not reset_allowed()
            action: refuse(why_not_reset())
