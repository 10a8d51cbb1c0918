"""SLIM training: ``slim-policy train`` (see slim_policy.train.cli) and ``train(TrainOptions)``.

Modules: config (training presets), options (run options, config overrides, resume identity), data
(demo windows -> batches, normalisation stats), sampler (deterministic data-parallel batch order), optim
(AdamW groups), schedule (warmup + cosine), loop (the loop), state (training checkpoints), diagnostics
(Stage-1 collapse statistics), ddp (torchrun process groups), plots (loss and diagnostics figures).

A run directory:
    run.json                     the run's identity (options, resolved configs) + dataset facts
    norm_stats.json              1st/99th percentiles of actions and proprio, computed once
    metrics.jsonl                one JSON object per optimiser step
    loss.png, diagnostics.png    figures (diagnostics: Stage 1)
    checkpoints/step_<N>/        see slim_policy.train.state
"""
