# DOC (paper 000, section 4.1) with eq. 33's amplitudes raised: J and R oscillate by +-80 %, the
# other four parameters (b0, L, km, ke) by +-50 %, at DOC's frequencies. The row of issue 13's table
# where the commissioned gains (kp 50, ki 200) lose their stability margin (J and R low together
# shorten the mechanical time constant J R / (km ke) up to 25x at 20 % each: the same gains act on a
# much faster plant) and adapting won (seeds 1-3: 35.9, 14.2, 17.4 adaptive against 44.7, 47.1, 50.4
# fixed, ISE after the first 5 ms).
extends: doc
name: strong-drift
drift:               # eq. 33: p(t) = p (1 + amplitude cos(omega t)); omega as in doc.yaml
  J: {amplitude: 0.8}
  R: {amplitude: 0.8}
  b0: {amplitude: 0.5}
  L: {amplitude: 0.5}
  km: {amplitude: 0.5}
  ke: {amplitude: 0.5}
