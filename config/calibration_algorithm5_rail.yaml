# The rail-grid calibration of algorithm #5, kept for provenance and for
# `calibration_file: config/calibration_algorithm5_rail.yaml`: fitted with
# `ttimpact reproduce --grid paper` + `ttimpact calibrate --responses report.json --mirror left=right`
# (the paper's experiment: target peaks of the left receptive field vs TTI, section 4.2;
# `right` mirrors `left`). The ring's closed-loop fit
# (config/calibration_algorithm5.yaml) is the default instead (docs/accuracy.md, "The ring").
# ttimpact calibration: generalised logistic E = A + (K-A)/(C + Q t^-B)^(1/V)
# (Skelton et al. 2022, eq. 18) per receptive field; TTI in seconds.
format: ttimpact_calibration
version: 1
model: generalised_logistic
receptive_fields:
  left:
    A: 0.013675906271225483
    K: 0.6151247650037007
    B: -0.6166097377258072
    C: 1.0
    Q: 0.6140387802044808
    V: 0.2532579980530164
    tti_range: [1.563, 9.376]
  right:
    A: 0.013675906271225483
    K: 0.6151247650037007
    B: -0.6166097377258072
    C: 1.0
    Q: 0.6140387802044808
    V: 0.2532579980530164
    tti_range: [1.563, 9.376]
metadata:
  algorithm: 5
  fixed: {C: 1.0}
  source: paper
  params: {}
  warmup_s: 5.0
  lag_s: 0.3
  mirrored: {right: left}
  fits:
    left:
      rms_residual: 0.0005529736513378963
      chi2: 0.13358383643000718
      residuals: [0.0009949905040226859, -0.0009995650438361717, 0.00014647693162396502,
        9.850106457039848e-05, 0.00022074350457790964, -0.00024373884600742413, 0.00010967389150289691]
      table4:
      - {tti: 1.563, n: 36, energy_mean: 0.07260929832894665, energy_sigma: 0.005782133163486907,
        estimate_plus_sigma: 1.4094096927376727, estimate_mean: 1.5386780369199886,
        estimate_minus_sigma: 1.690091872445605, relative_error: -0.015561076826622734}
      - {tti: 1.875, n: 24, energy_mean: 0.05990894714583798, energy_sigma: 0.004223946148493441,
        estimate_plus_sigma: 1.7699828719353985, estimate_mean: 1.909896641382814,
        estimate_minus_sigma: 2.071634143642061, relative_error: 0.01861154207083414}
      - {tti: 2.344, n: 48, energy_mean: 0.049968003307488594, energy_sigma: 0.003760887783122911,
        estimate_plus_sigma: 2.1555160008615752, estimate_mean: 2.336365149149905,
        estimate_minus_sigma: 2.549110325427843, relative_error: -0.003257188929221307}
      - {tti: 3.125, n: 60, energy_mean: 0.0386882368834146, energy_sigma: 0.0026334815618067717,
        estimate_plus_sigma: 2.890371769276922, estimate_mean: 3.1158598184606587,
        estimate_minus_sigma: 3.381118876412088, relative_error: -0.0029248580925892043}
      - {tti: 4.688, n: 72, energy_mean: 0.02789145923694984, energy_sigma: 0.0017845826087371287,
        estimate_plus_sigma: 4.282245777760059, estimate_mean: 4.639132210257567,
        estimate_minus_sigma: 5.070891992703087, relative_error: -0.010424016583283444}
      - {tti: 6.251, n: 48, energy_mean: 0.02240230706956936, energy_sigma: 0.0015223176868699735,
        estimate_plus_sigma: 5.745764033865844, estimate_mean: 6.359671202783001,
        estimate_minus_sigma: 7.158009521441566, relative_error: 0.01738461090753485}
      - {tti: 9.376, n: 72, energy_mean: 0.018357751661420077, energy_sigma: 0.001708458116605201,
        estimate_plus_sigma: 7.696457995891248, estimate_mean: 9.248041088783031,
        estimate_minus_sigma: 11.96600926438812, relative_error: -0.013647494797031583}
