# Cormorant statechart, profile `auv` (seeds 001/002): the station's stereo vision servos an AUV
# into the dock. Loaded at run time by sismic (see docs/statecharts.md). Guards and actions are
# calls into cormorant.charts.auv.AuvLogic; timeouts are named events of the service's clock.
# sensor_stale / sensor_fresh (event.stream: marker or nav) come from the service's freshness
# deadlines: the advance stops and backs off, servoing stops (zero thrust), a docked vehicle stays.
statechart:
  name: auv
  description: |
    Mode 30 (INS/DVL) approach until the marker is recognised (fitness >= 0.3), mode 32 visual
    servo (eqs 2-5), advance x_d = d_s - 30 t while the docking conditions (eq 6) hold, docked at
    d_f with the INS error reset, launch back to d_s for the next docking.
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
          - event: op_estop
            target: emergency
            action: declare_emergency('operator e-stop')
          - event: op_stop
            target: emergency
            action: declare_emergency('operator stop')
        states:
          - name: starting
            # shared with uaav (a restarted service resumes a held vehicle there); the auv
            # station has no clamp to hear: on to approach at once
            transitions:
              - target: approach
          - name: approach
            on entry: |
              begin_trial()
              set_mode(30)
            transitions:
              - event: marker
                guard: marker_recognised()
                target: visual_servo
              - event: op_start
                action: note('approaching on INS/DVL navigation')
          - name: visual_servo
            on entry: |
              set_mode(32)
              freeze_setpoint()
              restart_hold()
              start_timer('marker_lost', 'marker_lost_s')
            on exit: cancel_timer('marker_lost')
            transitions:
              - event: marker
                guard: marker_recognised() and not (docking_conditions_held() and inputs_fresh())
                action: start_timer('marker_lost', 'marker_lost_s')
              - event: marker
                guard: marker_recognised() and docking_conditions_held() and inputs_fresh()
                target: docking
              - event: marker_lost
                target: approach
                action: note('marker lost, back to INS/DVL navigation')
              - event: op_abort
                target: release
                action: operator_release()
          - name: docking
            initial: advance
            on entry: start_timer('marker_lost', 'marker_lost_s')
            on exit: cancel_timer('marker_lost')
            transitions:
              - event: marker
                guard: marker_recognised() and docking_conditions()
                action: start_timer('marker_lost', 'marker_lost_s')
              - event: marker
                guard: marker_recognised() and not docking_conditions()
                target: visual_servo
                action: note_conditions_broken()
              - event: marker_lost
                target: visual_servo
                action: note('marker lost during the advance')
              - event: sensor_stale
                target: visual_servo
                action: back_off(event.stream)
              - event: op_abort
                target: release
                action: operator_release()
            states:
              - name: advance
                on entry: start_advance()
                transitions:
                  - event: marker
                    guard: marker_recognised() and setpoint_at_d_f()
                    target: touchdown
              - name: touchdown
                transitions:
                  - event: marker
                    guard: seated()
                    target: locked
              - name: clamping
                # the auv profile has no clamp; kept so both profiles share the states
          - name: locked
            on entry: |
              docked()
              start_timer('launch', 'docked_hold_s')
            on exit: cancel_timer('launch')
            transitions:
              - event: launch
                guard: inputs_fresh()
                target: release
                action: note('launching for the next docking')
              - event: launch
                guard: not inputs_fresh()
                action: |
                  hold_stale_inputs()
                  start_timer('launch', 'docked_hold_s')
              - event: sensor_stale
                action: hold_stale(event.stream)
              - event: driver_lost
                action: hold_lost()
              - event: op_release
                target: release
                action: operator_release()
              - event: op_abort
                target: release
                action: operator_release()
          - name: release
            initial: opening
            states:
              - name: opening
                on entry: start_launch()
                transitions:
                  - event: marker
                    guard: setpoint_at_d_s()
                    target: detaching
              - name: detaching
                transitions:
                  - event: marker
                    guard: launched()
                    target: visual_servo
                    action: |
                      end_trial()
                      begin_trial()
      - name: emergency
        on entry: safe_state()
        transitions:
          - event: driver_lost
            action: declare_emergency('driver liveliness lost')
          - event: op_estop
            action: declare_emergency('operator e-stop')
          - event: op_stop
            action: note('thrusters already stopped')
          - event: op_reset
            guard: reset_allowed()
            target: operating
            action: note('operator reset')
          - event: op_reset
            guard: not reset_allowed()
            action: refuse(why_not_reset())
