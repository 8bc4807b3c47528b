// @ts-check
// GENERATED FILE, do not edit: `cormorant config --web-types > types.gen.js` (the page's folder)
// (from the JSON Schemas of service/cormorant/msgs/types.py and the dashboard's answers;
// tests/bus/test_bus.py fails when it is stale).

/**
 * @typedef {Object} Alarm
 * One alarm on the board.
 * @property {string} id - kind, and after a colon what it is about (driver_lost:stereo)
 * @property {("emergency"|"driver_lost"|"sensor_stale"|"holding"|"recorder_stopped"|"disk_low"|"node")} kind
 * @property {("critical"|"high"|"medium")} priority - critical | high | medium (ISA-18.2 priority)
 * @property {string} title - what is wrong, in a few words
 * @property {string} [detail] - the reason the station gave
 * @property {("unacknowledged"|"acknowledged"|"cleared")} state - unacknowledged (active, not answered) | acknowledged (active, answered) | cleared (the condition went, not answered yet)
 * @property {boolean} active - the condition is present now
 * @property {number} raised_at - when it was (last) raised, seconds (wall time)
 * @property {(number|null)} [cleared_at] - when its condition went, seconds
 * @property {(string|null)} [acknowledged_by] - the operator who acknowledged it
 * @property {(number|null)} [acknowledged_at] - when, seconds (wall time)
 * @property {number} [count] - times raised since it was last acknowledged
 */

/**
 * @typedef {Object} Bookmark
 * A moment of a trial an operator marked, with a note.
 * @property {number} id - bookmark id, unique in the index
 * @property {string} trial_id
 * @property {number} t - the moment marked, seconds (the trial's log time)
 * @property {string} [note] - what the operator wrote
 * @property {string} [author] - who marked it (the operator's name)
 * @property {number} created - when it was written, seconds (wall time)
 */

/**
 * @typedef {Object} BusInfo
 * @property {string} zid
 * @property {Array<string>} peers
 * @property {Array<string>} routers
 * @property {Object<string, Rejection>} rejections - malformed messages per key, as each process reports them (bus/report)
 * @property {Object<string, number>} [reports] - the processes whose bus report the dashboard has, and its age, seconds
 */

/**
 * @typedef {Object} BusReport
 * What one process of the station subscribes to, and what it rejected there.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {string} node - the process: its node name (cormorant node NAME)
 * @property {number} pid - its process id (a restarted node counts from zero again)
 * @property {Array<string>} [subscriptions] - key expressions it subscribes to or answers queries on
 * @property {Object<string, KeyRejections>} [rejections] - rejected payloads per key
 */

/**
 * @typedef {Object} CameraIntrinsics
 * One camera of the stereo pair, as ROS's ``sensor_msgs/CameraInfo`` holds it (pixels).
 * @property {string} [distortion_model] - plumb_bob (5 coefficients) or rational_polynomial (8 or more)
 * @property {Array<number>} k - intrinsics K, row-major 3x3, pixels
 * @property {Array<number>} d - distortion, OpenCV order (k1 k2 p1 p2 k3 ...)
 * @property {Array<number>} r - rectification rotation (raw camera to rectified), row-major 3x3
 * @property {Array<number>} p - projection of the rectified camera, row-major 3x4, pixels (the right camera's p[3] = -focal_px * baseline_m)
 */

/**
 * @typedef {Object} CameraModel
 * @property {Array<Array<number>>} raw_R_rect - rectified to raw left camera rotation
 * @property {number} fx
 * @property {number} fy
 * @property {number} cx
 * @property {number} cy
 * @property {number} width
 * @property {number} height
 */

/**
 * @typedef {Object} Chart
 * @property {string} name
 * @property {string} root
 * @property {string} profile
 * @property {Array<ChartState>} states
 * @property {Array<ChartTransition>} transitions
 */

/**
 * @typedef {Object} ChartState
 * @property {string} name
 * @property {(string|null)} parent
 * @property {Array<string>} children
 * @property {(string|null)} initial
 * @property {string} kind
 */

/**
 * @typedef {Object} ChartTransition
 * @property {string} source
 * @property {(string|null)} target
 * @property {(string|null)} event
 * @property {(string|null)} guard
 */

/**
 * @typedef {Object} Check
 * @property {string} name - drivers | calibration | tare | disk | clamp
 * @property {(boolean|null)} ok - passed, failed, or None: not run (and why in detail)
 * @property {string} [detail] - what was found, in words
 * @property {Object<string, *>} [values] - the figures it judged
 */

/**
 * @typedef {Object} ChecklistResult
 * @property {string} id - this run's id
 * @property {string} operator - who asked
 * @property {string} profile
 * @property {number} started - when it started, seconds (wall time)
 * @property {(number|null)} [finished] - when it ended, None while it runs
 * @property {boolean} running
 * @property {(boolean|null)} [ok] - every check run passed; None while it runs
 * @property {number} planned_trials
 * @property {boolean} clamp - the clamp check was asked for
 * @property {Array<Check>} [checks] - the checks done so far
 */

/**
 * @typedef {Object} ClampCmd
 * Clamp target. The two jaws move symmetrically; ``gap_m`` is the distance between them.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {("open"|"close"|"stop"|"move")} action - open: to the open limit; close: to target_gap_m (or until load); stop; move: to target_gap_m
 * @property {(number|null)} [target_gap_m] - jaw gap to reach, metres
 * @property {(number|null)} [speed_mps] - jaw gap rate, m/s (capped)
 * @property {(number|null)} [max_load_n] - stop closing at this jaw load, N
 * @property {string} [source] - who asked: service | operator | emergency
 * @property {string} [reason]
 */

/**
 * @typedef {Object} ClampStatus
 * Measured clamp state.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {number} gap_m - measured jaw gap, metres
 * @property {(number|null)} [target_gap_m]
 * @property {number} [speed_mps] - signed gap rate, m/s (negative = closing)
 * @property {number} [load_n] - jaw clamping load, newtons
 * @property {boolean} [moving]
 * @property {boolean} [limit_open]
 * @property {boolean} [limit_closed]
 * @property {(string|null)} [fault] - None, or stall | limit | comm | driver text
 */

/**
 * @typedef {Object} CommandReply
 * The service's answer to an operator command (reply to a query on ``service/command``).
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {boolean} accepted
 * @property {string} [reason]
 * @property {string} [state] - leaf state after the command
 * @property {(string|null)} [request_id]
 */

/**
 * @typedef {Object} DecisionLatency
 * How long the service took to decide, over its recent decisions.
 * @property {number} [count] - decisions in the window
 * @property {(number|null)} [p50_ms] - median, milliseconds
 * @property {(number|null)} [p99_ms] - 99th percentile, milliseconds
 * @property {(number|null)} [max_ms] - longest, milliseconds
 */

/**
 * @typedef {Object} DriverInfo
 * @property {("alive"|"stale"|"lost"|"unknown"|"offline"|"never"|"live")} status - alive (token held, stream live) | stale | lost (token gone) | unknown (no token seen) | or, with no token, the status of its stream
 * @property {(boolean|null)} token - its liveliness token: held, gone, or never seen
 * @property {(number|null)} since - when the token last changed, seconds
 * @property {(StreamInfo|null)} stream - the stream that shows the driver talking
 */

/**
 * @typedef {Object} Event
 * A decision with its reason: every transition and refusal, faults and alarms.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {string} kind - transition | refusal | emergency | operator | trial | info | fault (sensor_stale, sensor_fresh, disk_low, disk_ok, recorder_disk_full) | alarm (holding, hold_cleared, alarm_acknowledged) | supervisor (node_died, node_restarted) | selftest
 * @property {string} name - the chart event or command
 * @property {(string|null)} [source] - state left
 * @property {(string|null)} [target] - state entered
 * @property {string} [reason]
 * @property {Object<string, *>} [values] - the values that decided it
 * @property {(string|null)} [trial_id]
 */

/**
 * @typedef {Object} EventsAnswer
 * @property {Array<Event>} events - the recent events, oldest first
 */

/**
 * @typedef {Object} GearResult
 * Landing gear seen by stereo (seed 000 II.C), in the camera frame.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {boolean} detected
 * @property {([number, number, number]|null)} [center_m] - centre of the gear, camera frame, metres
 * @property {([number, number, number]|null)} [direction] - unit vector along the skids, camera frame
 * @property {(number|null)} [spacing_m] - distance between the skid axes, metres
 * @property {number} [points] - points used in the fit
 * @property {(number|null)} [fit_rmse_m]
 * @property {([number, number, number]|null)} [center_platform_m] - centre in the platform frame
 * @property {(number|null)} [yaw_platform_rad] - angle theta of the skids against the platform's y axis, radians
 * @property {(boolean|null)} [feasible] - clamp feasibility Phi <= 0 (eqs 1-3)
 * @property {(number|null)} [phi_m] - feasibility value Phi (eq 3), metres
 * @property {(number|null)} [theta_max_rad]
 * @property {(number|null)} [target_gap_m] - closure target for the clamp
 * @property {boolean} [in_touchdown_zone]
 * @property {(string|null)} [rejected] - why no gear is reported: what of the gear could not be measured
 * @property {boolean} [sweep_checked] - the jaws' sweep (from the jaw gap now to target_gap_m) was searched for obstructions: needs the platform pose and a detected gear
 * @property {Array<Obstruction>} [obstructions] - unrelated structure inside the jaws' sweep, largest first; the chart does not close while any is reported
 * @property {(number|null)} [frame_stamp] - stamp of the stereo pair it came from
 * @property {number} [ms] - processing time, milliseconds
 */

/**
 * @typedef {Object} Health
 * @property {string} dock
 * @property {boolean} ok - the service and every driver that holds a token are alive
 * @property {Object<string, DriverInfo>} drivers
 * @property {Object<string, NodeAlive>} nodes
 * @property {BusInfo} bus
 * @property {RecorderInfo} recorder
 * @property {Object<string, StreamInfo>} streams
 * @property {LeaseInfo} lease
 * @property {boolean} control - an operator token is configured
 * @property {number} live_clients
 * @property {(Processes|null)} [processes] - the supervisor's processes, None = no supervisor heard
 * @property {Latency} latency - bus round trip and the service's decision latency
 * @property {number} alarms - alarms on the board not yet acknowledged
 */

/**
 * @typedef {Object} KeyRejections
 * The payloads one process rejected on one key.
 * @property {number} count - payloads rejected since the process started
 * @property {string} [last_reason] - why the last one was rejected
 */

/**
 * @typedef {Object} LaneEntry
 * @property {number} t - when the chart entered this configuration, seconds (log time)
 * @property {string} leaf
 * @property {Array<string>} active
 */

/**
 * @typedef {Object} Latency
 * @property {(number|null)} [bus_rtt_ms] - the last status query's round trip to the service, milliseconds
 * @property {(number|null)} [bus_rtt_p50_ms] - median of the recent ones, ms
 * @property {(number|null)} [bus_rtt_p99_ms] - 99th percentile of the recent ones
 * @property {number} [probes] - status queries the figures are over
 * @property {number} [unanswered] - queries the service did not answer in time
 * @property {(ServiceStatus|null)} [service] - the service's last status: its decision latency, pending timeouts
 * @property {(number|null)} [age_s] - seconds since the last answer
 */

/**
 * @typedef {Object} LeaseInfo
 * @property {(string|null)} holder - operator holding the control lease, None = free
 * @property {(number|null)} expires_in_s - seconds until it lapses, None = free
 * @property {number} lease_s - how long a lease lasts after its last use, seconds
 */

/**
 * @typedef {Object} MarkerResult
 * 3D marker pose from RM-GA (seeds 001/002): marker frame in the camera frame.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {boolean} detected - fitness >= the recognition threshold (0.3)
 * @property {number} fitness
 * @property {([number, number, number]|null)} [position_m]
 * @property {([number, number, number, number]|null)} [quaternion_xyzw]
 * @property {number} [generations]
 * @property {Array<[number, number, number]>} [projected_left_px] - per sphere: u, v, radius in the left image, pixels
 * @property {Array<[number, number, number]>} [projected_right_px]
 * @property {(number|null)} [frame_stamp]
 * @property {number} [ms]
 */

/**
 * @typedef {Object} Meta
 * @property {string} dock
 * @property {("uaav"|"auv")} profile
 * @property {number} stale_s
 * @property {Object<string, number>} stale_after_s - each stream's staleness deadline, s
 * @property {number} offline_s
 * @property {boolean} control
 * @property {boolean} viewing_open
 * @property {boolean} viser
 * @property {number} clamp_gap_open_m
 * @property {number} clamp_gap_min_m
 * @property {CameraModel} camera
 */

/**
 * @typedef {Object} NavPose
 * INS/DVL dead-reckoning pose of the vehicle in the ``odom`` frame (x forward, z up).
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {[number, number, number]} position_m - x, y, z in the odom frame, metres
 * @property {number} yaw_rad - heading about z, radians
 * @property {[number, number, number]} [velocity_mps] - body-frame velocity, m/s
 * @property {number} [yaw_rate_radps]
 * @property {number} [mode] - control mode: 30 = INS/DVL navigation, 32 = visual servo
 * @property {number} [resets] - how many times the INS error was reset
 */

/**
 * @typedef {Object} NavReset
 * Reset the integrated INS error: the vehicle is at a known pose (docked).
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {[number, number, number]} position_m
 * @property {number} yaw_rad
 * @property {string} [reason]
 */

/**
 * @typedef {Object} NodeAlive
 * A node of the station seen by its liveliness token.
 * @property {boolean} alive
 */

/**
 * @typedef {Object} NodeInfo
 * One supervised process of the station.
 * @property {string} name - node name, e.g. gear, esp32, service
 * @property {(number|null)} [pid] - process id while running
 * @property {("starting"|"running"|"backoff"|"stopping"|"stopped"|"failed")} state
 * @property {number} [restarts] - times it was restarted after dying
 * @property {number} since - when it entered this state, seconds (wall time)
 * @property {(string|null)} [last_exit] - how it last ended: exit code or signal
 * @property {number} [nice] - scheduling niceness the supervisor gave it
 * @property {string} [command] - its command line, as ps shows it
 */

/**
 * @typedef {Object} NodesStatus
 * The station's processes as the supervisor sees them (``cormorant demo`` / ``up``).
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {number} supervisor_pid
 * @property {Array<NodeInfo>} [nodes]
 */

/**
 * @typedef {Object} Obstruction
 * Something other than the gear's skids inside the jaws' sweep: closing would trap it.
 * @property {("strand"|"debris")} kind - strand: long and thin (the twine of a net); debris: compact (a pebble, a shell)
 * @property {[number, number, number]} center_m - middle of its points in the sweep, camera frame, metres
 * @property {[number, number, number]} center_platform_m - the same in the platform frame, metres
 * @property {number} length_m - its extent along its longest direction on the deck, m
 * @property {number} width_m - its extent across that direction on the deck, metres
 * @property {number} height_m - its highest point above the deck, metres
 * @property {number} points - points of it seen inside the sweep
 */

/**
 * @typedef {Object} OperatorCommand
 * An operator's command as received by the service (also recorded).
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {("open"|"close"|"stop"|"estop"|"reset"|"release"|"start"|"abort"|"clamp_test")} command - clamp_test: close the empty clamp to its closed limit and open it again (the pre-trial check; refused with a vehicle on the platform)
 * @property {(number|null)} [target_gap_m]
 * @property {string} [operator] - who (never the token)
 * @property {(string|null)} [request_id]
 */

/**
 * @typedef {Object} PointCloud
 * Decimated gear point cloud for the dashboard, camera frame.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {Array<[number, number, number]>} [points_m]
 */

/**
 * @typedef {Object} PressureSample
 * Four piezoresistive channels under the platform, one sample.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {[number, number, number, number]} forces_n - force on sensors 1-4 (front-left, front-right, rear-left, rear-right), newtons
 * @property {number} [seq] - sample counter of the sensor board, wraps at 2^32
 */

/**
 * @typedef {Object} Processes
 * The station's processes, as its supervisor last said (``cormorant/{dock}/nodes``).
 * @property {number} supervisor_pid
 * @property {(number|null)} age_s - seconds since the supervisor said it
 * @property {Array<NodeInfo>} nodes
 */

/**
 * @typedef {Object} RecorderInfo
 * @property {boolean} alive
 * @property {boolean} enabled
 * @property {(number|null)} trials - trials in the index, None when it cannot be read
 * @property {(RecorderStatus|null)} [status] - the recorder's last status (free space, trial), None = never heard
 */

/**
 * @typedef {Object} RecorderStatus
 * The recorder's disk and what it writes, once a second.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {number} free_bytes - free space of the trial folder's file system, bytes
 * @property {number} total_bytes - size of that file system, bytes
 * @property {number} low_free_bytes - below this much free space the disk is nearly full (record.disk_low_bytes)
 * @property {boolean} disk_low - free_bytes < low_free_bytes
 * @property {(string|null)} [trial_id] - the trial being recorded, None between trials
 * @property {boolean} [writing] - false after a write failure until the next trial's file opens
 */

/**
 * @typedef {Object} Rejection
 * @property {number} count - payloads rejected on this key, every process of the dock
 * @property {string} last_reason
 * @property {Object<string, number>} [nodes] - of which each process (node name) rejected
 */

/**
 * @typedef {Object} ReplayEvent
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {string} kind - transition | refusal | emergency | operator | trial | info | fault (sensor_stale, sensor_fresh, disk_low, disk_ok, recorder_disk_full) | alarm (holding, hold_cleared, alarm_acknowledged) | supervisor (node_died, node_restarted) | selftest
 * @property {string} name - the chart event or command
 * @property {(string|null)} [source] - state left
 * @property {(string|null)} [target] - state entered
 * @property {string} [reason]
 * @property {Object<string, *>} [values] - the values that decided it
 * @property {(string|null)} [trial_id]
 * @property {number} t - when the recorder received it, seconds (log time)
 */

/**
 * @typedef {Object} ReplayImage
 * @property {number} t - when the recorder received the pair, seconds (log time)
 * @property {number} width
 * @property {number} height
 * @property {string} jpeg_b64 - the left image, JPEG, base64
 */

/**
 * @typedef {Object} ServiceStatus
 * The statechart service's answer to a status query (``service/status``).
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {("uaav"|"auv")} profile
 * @property {string} leaf - the innermost active state
 * @property {DecisionLatency} decisions - decision latency over the recent decisions
 * @property {Object<string, number>} [timers_s] - pending named timeouts, seconds left
 */

/**
 * @typedef {Object} SimTruth
 * Ground truth, simulator only.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {string} scenario
 * @property {("uaav"|"auv")} profile
 * @property {([number, number, number]|null)} [gear_center_m] - gear centre, camera frame
 * @property {([number, number, number]|null)} [gear_direction] - along the skids, camera frame
 * @property {(number|null)} [gear_spacing_m]
 * @property {([number, number, number]|null)} [gear_center_platform_m]
 * @property {(number|null)} [gear_yaw_platform_rad]
 * @property {([number, number, number]|null)} [marker_position_m] - marker origin, camera frame
 * @property {([number, number, number, number]|null)} [marker_quaternion_xyzw]
 * @property {([number, number, number]|null)} [vehicle_position_m] - vehicle, world frame
 * @property {(number|null)} [vehicle_yaw_rad]
 * @property {(number|null)} [ins_error_m]
 * @property {(number|null)} [clamp_gap_m]
 * @property {boolean} [held] - the clamp holds the gear / the poles are in the holes
 * @property {string} [phase] - what the simulated vehicle is doing
 * @property {Object<string, *>} [extras]
 */

/**
 * @typedef {Object} StateMsg
 * Active statechart configuration.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {("uaav"|"auv")} profile
 * @property {Array<string>} active - active states, outermost first
 * @property {string} leaf - the innermost active state
 * @property {(string|null)} [last_event]
 * @property {number} since - when the leaf state was entered, seconds
 * @property {(string|null)} [trial_id]
 * @property {(string|null)} [lease_holder] - operator holding the control lease
 * @property {Object<string, number>} [timers_s] - the chart's pending named timeouts: seconds left at stamp, by name
 */

/**
 * @typedef {Object} StereoCameraInfo
 * The stereo camera's calibration, from its driver: what every pair on ``sensor/stereo`` is.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {string} [frame_id] - the frame_id of the stereo pairs it describes
 * @property {number} width_px - image width of both cameras, pixels
 * @property {number} height_px - image height of both cameras, pixels
 * @property {CameraIntrinsics} left - the left camera
 * @property {CameraIntrinsics} right - the right camera
 * @property {Array<number>} right_R_left - rotation left -> right camera, row-major 3x3
 * @property {[number, number, number]} right_t_left_m - translation left -> right camera, metres
 * @property {number} baseline_m - distance between the optical centres, metres
 * @property {(Array<number>|null)} [platform_T_camera] - pose of the left camera in the platform frame, row-major 4x4 (metres), None when the rig's mounting is not calibrated
 * @property {string} [source] - where the driver got it: the calibration file, or the simulated camera
 */

/**
 * @typedef {Object} StreamInfo
 * @property {(number|null)} age_s - seconds since the last message, None = never
 * @property {("live"|"stale"|"offline"|"never")} status
 * @property {number} stale_after_s - silence after which the stream is stale: the charts' freshness deadline of that input, dashboard.stale_s for the streams the charts do not read
 * @property {number} count - messages received since the dashboard started
 */

/**
 * @typedef {Object} TactileEvent
 * One event of the tactile detector (seed 000 Sec. II.D-E), at the sample that completed it.
 * @property {number} t - time of the event, seconds
 * @property {("contact"|"settled"|"release_intent"|"detached"|"static_load")} type
 * @property {Object<string, *>} [detail]
 */

/**
 * @typedef {Object} TactileResult
 * Tactile interaction state (seed 000 II.D), one per pressure sample or decimated.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {("empty"|"contact"|"stable"|"interaction")} state - empty: nothing on the platform; stable/interaction: eq 13
 * @property {number} total_n - aggregate load of the valid channels above the empty tare, newtons
 * @property {number} [eta] - relative variation |delta mu| / B (eq 12)
 * @property {(number|null)} [baseline_n] - baseline load B (eq 11), newtons
 * @property {number} [threshold] - relative threshold theta of eq 13
 * @property {number} [mu_ref_n] - reference-window mean above the tare, newtons
 * @property {number} [mu_det_n] - detection-window mean above the tare, newtons
 * @property {[boolean, boolean, boolean, boolean]} [channels_ok] - healthy channels (False: dead, stuck or zero)
 * @property {Array<TactileEvent>} [events] - events since the last
 * @property {string} [phase] - detector phase: empty | candidate | occupied | contact | settled | rise | releasing | static
 * @property {number} [tare_n] - empty-platform offset of the aggregate, newtons
 * @property {boolean} [valid] - aggregate valid: enough healthy channels, activated together
 */

/**
 * @typedef {Object} ThrusterCmd
 * Desired body velocities for the vehicle's thrusters (the output of eqs 2-5 of seed 001).
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {number} [surge_mps]
 * @property {number} [sway_mps]
 * @property {number} [heave_mps]
 * @property {number} [yaw_radps]
 * @property {number} [mode] - 30 = navigation, 32 = visual servo, 0 = stop
 */

/**
 * @typedef {Object} TrialInfo
 * One recorded trial.
 * @property {string} id - trial id (the file is <id>.mcap)
 * @property {number} start - trial start, seconds (the service's clock)
 * @property {(number|null)} [end] - trial end, seconds; None while it runs
 * @property {(string|null)} [profile] - uaav | auv
 * @property {(string|null)} [scenario]
 * @property {(string|null)} [outcome] - the service's outcome; 'recording' while it runs, 'interrupted' when the recorder stopped before the trial ended
 * @property {Object<string, *>} [timings] - clamp_time_s, release_time_s, docking_time_s (s)
 * @property {string} path - MCAP file, relative to the index's directory
 * @property {number} [bytes] - size of the MCAP file, bytes
 * @property {Object<string, number>} [counts] - messages per topic
 * @property {number} [dropped] - messages the recorder dropped (queue full)
 * @property {boolean} [keep] - marked by an operator: never removed by retention
 * @property {Array<Bookmark>} [bookmarks] - operators' bookmarks and notes, by time
 * @property {(Object<string, *>|null)} [selftest] - the pre-trial checklist's result that preceded this trial
 */

/**
 * @typedef {Object} TrialMoment
 * What the station showed at one moment of a recorded trial.
 * @property {number} t - the moment, seconds (log time)
 * @property {(LaneEntry|null)} state - the chart's configuration then
 * @property {(GearResult|null)} [gear]
 * @property {(MarkerResult|null)} [marker]
 * @property {(ClampStatus|null)} [clamp]
 * @property {(NavPose|null)} [nav]
 * @property {(TactileResult|null)} [tactile]
 * @property {(ThrusterCmd|null)} [thrusters]
 * @property {(Object<string, *>|null)} [envelope] - the docking envelope then
 * @property {(ReplayImage|null)} [image]
 */

/**
 * @typedef {Object} TrialTimelineAnswer
 * A recorded trial for replay: its span, state lane, events, traces and bookmarks.
 * @property {string} id
 * @property {number} start_s - first message, seconds (log time)
 * @property {number} end_s - last message, seconds (log time)
 * @property {(string|null)} profile
 * @property {Array<LaneEntry>} lane - each change of the active configuration
 * @property {Array<ReplayEvent>} events
 * @property {Object<string, Object<string, Array<(number|null)>>>} traces - columns by trace (pressure p1-p4; load total, baseline, threshold; clamp gap_m, load_n; nav x, y, z, yaw; thrusters surge, sway, heave, yaw; fitness), each with its t, bucketed to bucket_s
 * @property {number} bucket_s - the traces' time resolution, seconds
 * @property {Array<Bookmark>} bookmarks
 */

/**
 * @typedef {Object} WhoAmI
 * @property {("viewer"|"operator")} role
 * @property {string} name
 * @property {boolean} control
 * @property {boolean} viewing_open
 * @property {LeaseInfo} lease
 */

/**
 * @typedef {Object} WorldCommand
 * What a driver twin in another process does to the simulated world.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {("clamp"|"nav"|"thrusters")} device
 * @property {(ClampCmd|null)} [clamp]
 * @property {(NavReset|null)} [nav_reset]
 * @property {(ThrusterCmd|null)} [thrusters]
 */

/**
 * @typedef {Object} WorldFault
 * A scenario's fault for a driver twin in another process, at its simulated time.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {string} device - stereo | pressure | clamp | nav | thrusters | all
 * @property {("stop"|"freeze"|"noise"|"stall"|"resume"|"restart")} kind
 */

/**
 * @typedef {Object} WorldSample
 * One physics step of the simulated world, for the driver twins in other processes.
 * @property {number} stamp - time of the measurement or decision, seconds
 * @property {number} world - which world: the simulated station's restarts so far
 * @property {number} t_s - simulated time since the world was made, seconds
 * @property {[number, number, number, number]} forces_n - the four platform sensors after this step, newtons
 * @property {ClampStatus} clamp - the clamp mechanism after this step
 * @property {NavPose} nav - the dead-reckoned pose after this step
 */

export {};
