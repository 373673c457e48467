# Recommended channel spec written by `realm-sim tune` from models/ameca_channels.yaml.
# Motions: runs/tune_example_data/train/clip_0000/listener.npz, runs/tune_example_data/train/clip_0001/listener.npz.
# Per group, the knee of the Pareto front of tracking rmse against achieved jerk among settings that
# pass the fidelity checks (docs/tuning.md); recommendation.json holds the numbers.
# eyelids: kept the current values: knee of the rmse-jerk front (11 of 15 feasible settings on it);
#     tracking rmse 1.69% of span, jerk 1543 span/s^3, peak force 0.35 of forcerange; blink probe
#     keeps 99% of the lid travel
# gaze: kept the current values: knee of the rmse-jerk front (11 of 15 feasible settings on it);
#     tracking rmse 0.72% of span, jerk 556 span/s^3, peak force 0.09 of forcerange
# head: limits ×2, kp ×1: knee of the rmse-jerk front (5 of 6 feasible settings on it); tracking rmse
#     0.47% of span (-24%), jerk 71 span/s^3 (+34%), peak force 0.15 of forcerange; nod probe keeps
#     96% of the amplitude at 33 ms lag
# jaw: limits ×0.5, kp ×1: knee of the rmse-jerk front (10 of 15 feasible settings on it); tracking
#     rmse 0.23% of span (-0%), jerk 42 span/s^3 (-7%), peak force 0.05 of forcerange
# brows: kept the current values: knee of the rmse-jerk front (11 of 15 feasible settings on it);
#     tracking rmse 0.94% of span, jerk 386 span/s^3, peak force 0.01 of forcerange
# lips: limits ×0.5, kp ×1: knee of the rmse-jerk front (5 of 15 feasible settings on it); tracking
#     rmse 0.23% of span (-0%), jerk 50 span/s^3 (-4%), peak force 0.00 of forcerange
# nose: kept the current values: the motions do not move this group's channels
# Validation of this whole spec: blink travel 99%, nod amplitude 96%, nod lag 33 ms, passed; 0 violations.
timing:
  fps: 30
  servo_hz: 300
  physics_hz: 600
channels:
- name: jaw_pitch
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 1.0
  v_max: 6.75
  a_max: 146.5
  j_max: 3180.0
  actuators:
  - jaw_pitch
  joint:
    scale: -0.3
    offset: 0.3
  kp: 115.0
- name: jaw_yaw
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.5
  v_max: 3.385
  a_max: 73.5
  j_max: 1590.0
  actuators:
  - jaw_yaw
  joint:
    scale: 0.24
    offset: -0.12
  kp: 115.0
- name: brow_inner_left
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.5
  v_max: 6.77
  a_max: 147.0
  j_max: 3180.0
  actuators:
  - brow_inner_left
  joint:
    scale: 0.012
    offset: -0.006
- name: brow_inner_right
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.5
  v_max: 6.77
  a_max: 147.0
  j_max: 3180.0
  actuators:
  - brow_inner_right
  joint:
    scale: 0.012
    offset: -0.006
- name: brow_outer_left
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.5
  v_max: 6.77
  a_max: 147.0
  j_max: 3180.0
  actuators:
  - brow_outer_left
  joint:
    scale: 0.012
    offset: -0.006
- name: brow_outer_right
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.5
  v_max: 6.77
  a_max: 147.0
  j_max: 3180.0
  actuators:
  - brow_outer_right
  joint:
    scale: 0.012
    offset: -0.006
- name: eyelid_upper_left
  unit: normalized
  q_min: -1.0
  q_max: 2.0
  q0: 1.0
  v_max: 41.6
  a_max: 1510.0
  j_max: 49600.0
  actuators:
  - eyelid_upper_left
  joint:
    scale: 0.55
    offset: -0.55
- name: eyelid_upper_right
  unit: normalized
  q_min: -1.0
  q_max: 2.0
  q0: 1.0
  v_max: 41.6
  a_max: 1510.0
  j_max: 49600.0
  actuators:
  - eyelid_upper_right
  joint:
    scale: 0.55
    offset: -0.55
- name: eyelid_lower_left
  unit: normalized
  q_min: -1.0
  q_max: 2.0
  q0: 0.0
  v_max: 27.1
  a_max: 587.0
  j_max: 12700.0
  actuators:
  - eyelid_lower_left
  joint:
    scale: 0.25
    offset: 0.0
- name: eyelid_lower_right
  unit: normalized
  q_min: -1.0
  q_max: 2.0
  q0: 0.0
  v_max: 27.1
  a_max: 587.0
  j_max: 12700.0
  actuators:
  - eyelid_lower_right
  joint:
    scale: 0.25
    offset: 0.0
- name: gaze_pitch
  unit: rad
  q_min: -1.1
  q_max: 1.1
  q0: 0.0
  v_max: 14.9
  a_max: 323.0
  j_max: 6990.0
  actuators:
  - eye_left_pitch
  - eye_right_pitch
  joint:
    scale: 0.45
    offset: 0.0
- name: gaze_yaw
  unit: rad
  q_min: -2.3
  q_max: 2.3
  q0: 0.0
  v_max: 31.1
  a_max: 675.0
  j_max: 14600.0
  actuators:
  - eye_left_yaw
  - eye_right_yaw
  joint:
    scale: 0.3
    offset: 0.0
- name: head_pitch
  unit: rad
  q_min: -0.5
  q_max: 0.3
  q0: 0.0
  v_max: 5.66
  a_max: 71.0
  j_max: 894.0
  actuators:
  - neck_pitch
  joint:
    scale: 1.0
    offset: 0.0
  kp: 450.0
- name: head_yaw
  unit: rad
  q_min: -0.5
  q_max: 0.5
  q0: 0.0
  v_max: 5.66
  a_max: 71.0
  j_max: 894.0
  actuators:
  - neck_yaw
  joint:
    scale: 1.0
    offset: 0.0
  kp: 450.0
- name: head_roll
  unit: rad
  q_min: -0.3
  q_max: 0.3
  q0: 0.0
  v_max: 5.66
  a_max: 71.0
  j_max: 894.0
  actuators:
  - neck_roll
  joint:
    scale: 1.0
    offset: 0.0
  kp: 450.0
- name: lip_corner_raise_left
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.47
  v_max: 3.59
  a_max: 77.5
  j_max: 1685.0
  actuators:
  - lip_corner_left
  joint:
    scale: 0.016
    offset: -0.00752
  kp: 1125.0
- name: lip_corner_raise_right
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.47
  v_max: 3.59
  a_max: 77.5
  j_max: 1685.0
  actuators:
  - lip_corner_right
  joint:
    scale: 0.016
    offset: -0.00752
  kp: 1125.0
- name: lip_top_raise_left
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.3
  v_max: 4.74
  a_max: 102.5
  j_max: 2225.0
  actuators:
  - lip_top_left
  joint:
    scale: 0.006
    offset: -0.0018
  kp: 1125.0
- name: lip_top_raise_right
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.3
  v_max: 4.74
  a_max: 102.5
  j_max: 2225.0
  actuators:
  - lip_top_right
  joint:
    scale: 0.006
    offset: -0.0018
  kp: 1125.0
- name: lip_top_raise_mid
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.3
  v_max: 4.74
  a_max: 102.5
  j_max: 2225.0
  actuators:
  - lip_top_mid
  joint:
    scale: 0.006
    offset: -0.0018
  kp: 1125.0
- name: nose_wrinkle
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.0
  v_max: 13.5
  a_max: 293.0
  j_max: 6360.0
  actuators:
  - nose_wrinkle
  joint:
    scale: 0.004
    offset: 0.0
