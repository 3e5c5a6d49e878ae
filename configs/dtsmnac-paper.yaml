# DTSMNAC as printed: the paper's §3-5 with only the errata docs/controller.md justifies (the
# bus's dead time and hold, the friction sign, the nominal prior and units, the update sign from
# (38), the pairing, the projection, c_G, (58)) and the α-β filter on the encoder, without which
# the one-step law on quantised q hits the clamp within 0.3 s. Measured against the default
# design in docs/controller.md ("DTSMNAC as printed").
# Use with:  hil run --config configs/dtsmnac-paper.yaml

controller:
  kind: dtsmnac
  dtsmnac:
    reaching_memory: [0.0, 0.0]     # the reaching law (25) as printed: deadbeat on S
    kd: [100.0, 100.0]              # the μ = 0 design's K_d (default 130 goes with μ = 0.75)
    observer_hz: 30.0               # the μ = 0 design's filter (default 40 goes with μ = 0.75)
    eta: [0.001, 0.001]             # η T0 sat(S/φ) of (25) on: 1e-6 rad a step (3e-3 still runs, 1e-2 diverges)
    delta: [1.0e-6, 1.0e-6]         # τ_Δ = −Δ sat(S/φ) on, the same size as η T0
    gamma_delta: 1.0e-4             # δ̂ of (28) learns (1e-3: drifts to the bound, diverges after ~45 s)
    s_weight: 1.0                   # (39)-(41) driven by S ...
    composite: 0.0                  # ... not by the model's prediction error ν
    kappa: 0.0                      # S as is, no robust normalisation
    neurons: 5                      # the paper's m for F̂ and Ĝ
    centres_on_path: false          # seeded uniform centres in [−1, 1]^4 ...
    sigma_f: 2.0                    # ... with δ̂'s width
    sigma_g: 2.0
    regressor: state                # ζ of (23): the (predicted) measured state, not the reference
    integral_clip: 1000.0           # the sum of (13) unclipped
    leakage: 0.0                    # no σ-modification: only the projection onto Ω_θ bounds θ̂
    recovery_band: [.inf, .inf]     # no recovery governor: the law meets a jolt as printed
