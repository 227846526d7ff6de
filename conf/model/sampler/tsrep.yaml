# Adjacent, non-overlapping anchor/positive; l_pos in [30 %, 70 %] of the shortest series.
_target_: src.sampling.tsrep.TSRepSampler
min_frac: 0.3
max_frac: 0.7
