# The paper's Water Monitoring Robot ("boat") dataset: 6 channels (latitude, longitude,
# sin/cos heading, left/right motor power), 9 classes, 1000 runs.
# Files (REFERENCE.md §5): `python -m src.data.download wmr` puts them in data/wmr/.
name: wmr_${.variant}
root: data/wmr            # folder of the published .npz files
variant: fixed            # fixed: zero-padded to 440 steps | varying: NaN end padding removed
eval_split: val_test      # val_test: the val and test files together (paper Table 4: 800 / 200) | test
loader:
  _target_: src.data.published.load_published
  _partial_: true
  dataset: wmr
  root: ${..root}
  variant: ${..variant}
  eval_split: ${..eval_split}
batch_size: 64            # paper Table 9
eval_batch_size: 512
standardise: false       # the published _std_ files are standardised already (as the reference uses them);
                          # true re-standardises with train statistics
zero_padding: true        # trailing all-zero steps are padding: never in the statistics, kept at 0
eval:
  nominal_class: "0"      # paper: class 0 is nominal
  classify: true
  cv10: false
