# ttimpact calibration: generalised logistic E = A + (K-A)/(C + Q t^-B)^(1/V)
# (Skelton et al. 2022, eq. 18) per receptive field; TTI in seconds.
format: ttimpact_calibration
version: 1
model: generalised_logistic
receptive_fields:
  left:
    A: 0.04933178954752046
    K: 1.0092236214650687
    B: -0.538059615620775
    C: 1.0
    Q: 0.03261619915834546
    V: 0.020000000000042165
    tti_range: &id001
    - 1.563
    - 9.376
  right:
    A: 0.04933178954752046
    K: 1.0092236214650687
    B: -0.538059615620775
    C: 1.0
    Q: 0.03261619915834546
    V: 0.020000000000042165
    tti_range: *id001
metadata:
  algorithm: 4
  fixed:
    C: 1.0
  source: ttimpact reproduce --grid paper (algorithm 4, tuned preset of ttimpact_ros/core/tuned.py),
    then ttimpact calibrate --responses report.json; 'right' mirrors 'left'
  fits:
    left:
      rms_residual: 0.0009934752774011881
      chi2: 0.1351365034446472
      residuals:
      - 0.0016976148079135556
      - -0.001726584470083753
      - 3.8814209366772046e-05
      - 0.00022554392994297845
      - 0.0006389635263448351
      - -0.0006054903480463419
      - 0.00046764555221941867
      table4:
      - tti: 1.563
        n: 36
        energy_mean: 0.17685326367306212
        energy_sigma: 0.011363233626015722
        estimate_plus_sigma: 1.4221325031788192
        estimate_mean: 1.5435078088355083
        estimate_minus_sigma: 1.681707850341708
        relative_error: -0.012471011621555748
      - tti: 1.875
        n: 24
        energy_mean: 0.15016442709990466
        energy_sigma: 0.00868610355584233
        estimate_plus_sigma: 1.7718073173761604
        estimate_mean: 1.9021465394951957
        estimate_minus_sigma: 2.0493474279077577
        relative_error: 0.01447815439743773
      - tti: 2.344
        n: 48
        energy_mean: 0.12700940051096646
        energy_sigma: 0.0077368560937476575
        estimate_plus_sigma: 2.177452686036324
        estimate_mean: 2.3431122907922055
        estimate_minus_sigma: 2.533059143082726
        relative_error: -0.00037871553233547427
      - tti: 3.125
        n: 60
        energy_mean: 0.1011467544711195
        energy_sigma: 0.005696120358368034
        estimate_plus_sigma: 2.906649277095119
        estimate_mean: 3.1160840398993686
        estimate_minus_sigma: 3.3584081720944376
        relative_error: -0.0028531072322020633
      - tti: 4.688
        n: 72
        energy_mean: 0.07590531115096787
        energy_sigma: 0.004016465898206097
        estimate_plus_sigma: 4.284188111103904
        estimate_mean: 4.627329078703162
        estimate_minus_sigma: 5.043432908674904
        relative_error: -0.012941749423386932
      - tti: 6.251
        n: 48
        energy_mean: 0.06324712596445654
        energy_sigma: 0.003188132975162332
        estimate_plus_sigma: 5.786994750773817
        estimate_mean: 6.374691358506011
        estimate_minus_sigma: 7.157019886635164
        relative_error: 0.019787451368742704
      - tti: 9.376
        n: 72
        energy_mean: 0.05530122335120621
        energy_sigma: 0.004600077953467061
        estimate_plus_sigma: 7.202926641333384
        estimate_mean: 9.088441438035192
        estimate_minus_sigma: 14.997621135092508
        relative_error: -0.0306696418477824
