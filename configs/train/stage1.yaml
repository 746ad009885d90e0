# Stage 1 — depth pretraining (masked L1 + 0.5 × gradient term) of tokenizer, encoder and decoder.
epochs: 12
batch: 16
lr: 5.0e-4
weight_decay: 1.0e-2
warmup_frac: 0.05
grad_clip: 1.0
lambda_grad: 0.5
val_fraction: 0.1
