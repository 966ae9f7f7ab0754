# ttimpact calibration: generalised logistic E = A + (K-A)/(C + Q t^-B)^(1/V)
# (Skelton et al. 2022, eq. 18) per receptive field; TTI in seconds.
format: ttimpact_calibration
version: 1
model: generalised_logistic
receptive_fields:
  left:
    A: 0.31423671700111416
    K: 0.45562708919576805
    B: -29.99999999990509
    C: 1.0
    Q: 4.073800177328751e-07
    V: 10.896922650326346
    tti_range: [1.563, 9.376]
  right:
    A: 0.31423671700111416
    K: 0.45562708919576805
    B: -29.99999999990509
    C: 1.0
    Q: 4.073800177328751e-07
    V: 10.896922650326346
    tti_range: [1.563, 9.376]
metadata:
  algorithm: dis
  source: ttimpact accuracy --fit-dis-calibration config/calibration_dis.yaml --grid
    paper --dis-preset medium
  method: dis
  preset: medium
  fixed: {C: 1.0}
  grid: paper
  seed: 0
  recordings: 360
  frames: 610596
  warmup_s: 5.0
  lag_s: 0.3
  response: mean DIS flow magnitude (pixels per frame) in the receptive field's window;
    target peak per recording (section 4.2)
  mirrored: [right]
  seconds: 472.9810388140004
  fits:
    left:
      rms_residual: 0.006288100788908851
      chi2: 0.02157185649228765
      residuals: [-5.3021099709338326e-05, 0.004393371542556701, -0.008626483257986928,
        0.012951301992864928, -0.0006843371804214349, -0.003431465319019944, 0.001755348298632442]
      table4:
      - {tti: 1.563, n: 36, energy_mean: 0.4525226139360004, energy_sigma: 0.13050089220394218,
        estimate_plus_sigma: .nan, estimate_mean: 1.5640209441090651, estimate_minus_sigma: 4.6812948326858175,
        relative_error: 0.0006531952073353611}
      - {tti: 1.875, n: 24, energy_mean: 0.41514745478828746, energy_sigma: 0.13940995107242235,
        estimate_plus_sigma: .nan, estimate_mean: 1.844316251754275, estimate_minus_sigma: .inf,
        relative_error: -0.01636466573105331}
      - {tti: 2.344, n: 48, energy_mean: 0.35788639293362695, energy_sigma: 0.10431455992683321,
        estimate_plus_sigma: .nan, estimate_mean: 2.5026899254170387, estimate_minus_sigma: .inf,
        relative_error: 0.06770048012672307}
      - {tti: 3.125, n: 60, energy_mean: 0.3508726589381695, energy_sigma: 0.11848975947359049,
        estimate_plus_sigma: .nan, estimate_mean: 2.667100450324974, estimate_minus_sigma: .inf,
        relative_error: -0.1465278558960084}
      - {tti: 4.688, n: 72, energy_mean: 0.32130676818390685, energy_sigma: 0.11396567937188656,
        estimate_plus_sigma: 1.7162474580339313, estimate_mean: 4.847995784034108,
        estimate_minus_sigma: .inf, relative_error: 0.034128793522634}
      - {tti: 6.251, n: 48, energy_mean: 0.3143169612934192, energy_sigma: 0.08829356901173799,
        estimate_plus_sigma: 1.9366331297260064, estimate_mean: 24.66318187116845,
        estimate_minus_sigma: .inf, relative_error: 2.945477822935282}
      - {tti: 9.376, n: 72, energy_mean: 0.3171423110697005, energy_sigma: 0.11188802530628382,
        estimate_plus_sigma: 1.7550757043479426, estimate_mean: 6.696339336460388,
        estimate_minus_sigma: .inf, relative_error: -0.2857999854457777}
  total_seconds: 473.4281744379996
