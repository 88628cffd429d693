# Conditions of scripts/evaluate_robustness.py: each is a set of env_kwargs applied on top of
# the policy's training environment (SI units: m, rad, N). The noise levels are of the order of
# the sensors and drives of CTR prototypes: electromagnetic trackers report the tip to a few
# tenths of a millimetre, and the carriages' encoders and backlash leave ~0.1 deg / ~0.05 mm
# per increment. Domain randomisation scales each tube's moduli and precurvature by
# U(1 - w, 1 + w) every episode: robots the policy never saw (manufacturing spread is ~5 %).
# The tip force is an unmodelled, unobserved disturbance (tissue contact), a new direction each
# episode; a lateral 0.02 N deflects the three_tube robot's tip by 0.3 mm at the default
# translations (70 mm exposed) and by 7 mm fully extended (228 mm).
conditions:
  nominal: {}
  tip sensor noise 0.2 mm:
    observation_noise_tip: 2.0e-4
  tip sensor noise 0.5 mm:
    observation_noise_tip: 5.0e-4
  actuation noise 0.1 deg, 0.05 mm:
    actuation_noise_rotation: 1.745e-3
    actuation_noise_translation: 5.0e-5
  robot randomised 5 %:
    domain_randomization: {youngs_modulus: 0.05, shear_modulus: 0.05, precurvature: 0.05}
  robot randomised 10 %:
    domain_randomization: {youngs_modulus: 0.10, shear_modulus: 0.10, precurvature: 0.10}
  tip force 0.02 N:
    tip_load: {random_force: 0.02}
