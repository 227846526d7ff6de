# TS-TCC's augmentations (HAR defaults), drawn for every batch within each series' length.
_target_: src.sampling.crops.TSTCCAugmentSampler
scale_loc: 2.0           # weak: x * N(2, 1.1) per series and channel
scale_sigma: 1.1         # the reference's jitter_scale_ratio
jitter_sigma: 0.8        # strong: + N(0, 0.8) after the permutation (jitter_ratio)
max_segments: 8          # strong: 1 .. 7 segments (max_seg)
