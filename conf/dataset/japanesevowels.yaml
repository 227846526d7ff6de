# JapaneseVowels (aeon bundled): 12 LPC cepstrum channels, varying length 7-29, 9 speakers,
# published split 270 train / 370 test.
name: japanesevowels
loader:
  _target_: src.data.aeon_bundled.load_aeon
  _partial_: true
  name: JapaneseVowels
batch_size: 64
eval_batch_size: 512
standardise: true
eval:
  nominal_class: "1"
  classify: true
  cv10: false
