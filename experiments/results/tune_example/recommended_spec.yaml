# Recommended channel spec written by `realm-sim tune` from models/ameca_channels.yaml.
# Motions: runs/tune_example_data/train/clip_0000/listener.npz, runs/tune_example_data/train/clip_0001/listener.npz.
# Per group, the knee of the Pareto front of tracking rmse against achieved jerk among settings that
# pass the fidelity checks (docs/tuning.md); recommendation.json holds the numbers.
# eyelids: limits ×2, kp ×0.5: knee of the rmse-jerk front (9 of 15 feasible settings on it); tracking
#     rmse 1.74% of span (-1%), jerk 1042 span/s^3 (-28%), peak force 0.23 of forcerange; blink probe
#     keeps 96% of the lid travel
# gaze: limits ×2, kp ×0.5: knee of the rmse-jerk front (10 of 15 feasible settings on it); tracking
#     rmse 0.72% of span (+2%), jerk 452 span/s^3 (-17%), peak force 0.06 of forcerange
# head: limits ×2, kp ×1: knee of the rmse-jerk front (5 of 6 feasible settings on it); tracking rmse
#     0.46% of span (-25%), jerk 65 span/s^3 (+19%), peak force 0.15 of forcerange; nod probe keeps
#     96% of the amplitude at 33 ms lag
# jaw: limits ×0.5, kp ×1: knee of the rmse-jerk front (10 of 15 feasible settings on it); tracking
#     rmse 0.23% of span (-0%), jerk 42 span/s^3 (-7%), peak force 0.05 of forcerange
# brows: limits ×1.5, kp ×1: knee of the rmse-jerk front (13 of 15 feasible settings on it); tracking
#     rmse 0.75% of span (-19%), jerk 454 span/s^3 (+31%), peak force 0.01 of forcerange
# lips: limits ×0.5, kp ×1: knee of the rmse-jerk front (5 of 15 feasible settings on it); tracking
#     rmse 0.23% of span (-0%), jerk 50 span/s^3 (-4%), peak force 0.00 of forcerange
# nose: kept the current values: the motions do not move this group's channels
# Validation of this whole spec: blink travel 96%, nod amplitude 96%, nod lag 33 ms, passed; 0 violations.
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
  v_max: 10.155
  a_max: 220.5
  j_max: 4770.0
  actuators:
  - brow_inner_left
  joint:
    scale: 0.012
    offset: -0.006
  kp: 1125.0
- name: brow_inner_right
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.5
  v_max: 10.155
  a_max: 220.5
  j_max: 4770.0
  actuators:
  - brow_inner_right
  joint:
    scale: 0.012
    offset: -0.006
  kp: 1125.0
- name: brow_outer_left
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.5
  v_max: 10.155
  a_max: 220.5
  j_max: 4770.0
  actuators:
  - brow_outer_left
  joint:
    scale: 0.012
    offset: -0.006
  kp: 1125.0
- name: brow_outer_right
  unit: normalized
  q_min: 0.0
  q_max: 1.0
  q0: 0.5
  v_max: 10.155
  a_max: 220.5
  j_max: 4770.0
  actuators:
  - brow_outer_right
  joint:
    scale: 0.012
    offset: -0.006
  kp: 1125.0
- name: eyelid_upper_left
  unit: normalized
  q_min: -1.0
  q_max: 2.0
  q0: 1.0
  v_max: 83.2
  a_max: 3020.0
  j_max: 99200.0
  actuators:
  - eyelid_upper_left
  joint:
    scale: 0.55
    offset: -0.55
  kp: 0.4
- name: eyelid_upper_right
  unit: normalized
  q_min: -1.0
  q_max: 2.0
  q0: 1.0
  v_max: 83.2
  a_max: 3020.0
  j_max: 99200.0
  actuators:
  - eyelid_upper_right
  joint:
    scale: 0.55
    offset: -0.55
  kp: 0.4
- name: eyelid_lower_left
  unit: normalized
  q_min: -1.0
  q_max: 2.0
  q0: 0.0
  v_max: 54.2
  a_max: 1174.0
  j_max: 25400.0
  actuators:
  - eyelid_lower_left
  joint:
    scale: 0.25
    offset: 0.0
  kp: 0.4
- name: eyelid_lower_right
  unit: normalized
  q_min: -1.0
  q_max: 2.0
  q0: 0.0
  v_max: 54.2
  a_max: 1174.0
  j_max: 25400.0
  actuators:
  - eyelid_lower_right
  joint:
    scale: 0.25
    offset: 0.0
  kp: 0.4
- name: gaze_pitch
  unit: rad
  q_min: -1.1
  q_max: 1.1
  q0: 0.0
  v_max: 29.8
  a_max: 646.0
  j_max: 13980.0
  actuators:
  - eye_left_pitch
  - eye_right_pitch
  joint:
    scale: 0.45
    offset: 0.0
  kp: 0.4
- name: gaze_yaw
  unit: rad
  q_min: -2.3
  q_max: 2.3
  q0: 0.0
  v_max: 62.2
  a_max: 1350.0
  j_max: 29200.0
  actuators:
  - eye_left_yaw
  - eye_right_yaw
  joint:
    scale: 0.3
    offset: 0.0
  kp: 0.4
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
