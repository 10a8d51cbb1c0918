"""SLIM: a language-conditioned visuomotor policy (Mixture-of-Transformers over observation latents and
continuous action tokens, trained by masked trajectory prediction then flow matching).

Modules: config (presets), vision_config (the vision encoder kinds and one config block each), vision (the
ViT, + vision_weights), conv_encoder, encoders (builds the kind's encoder), language, trunk, model, flow (time
convention and the Euler integrator), objectives, ema, sampling, normalize, checkpoint, params, adapter,
bench, cli.

It needs the [policy] extra (``pip install 'slim-bench[policy]'``: torch and the language encoder); without it
this import fails with a MissingExtra that says so.
"""
from slim_policy.cpu_kernels import pin as _pin_cpu_kernels

# Before anything runs a torch op: the same kernels, so the same bits, on every x86-64 CPU (cpu_kernels).
_pin_cpu_kernels()

from slim_envs.extras import require  # noqa: E402

# torch alone: the GPU training box (scripts/gpu_train.sh) trains from packed embeddings, without the
# language-encoder packages; the encoder that needs them says so when it is built.
require("policy", "the SLIM policy (slim_policy)", ("torch",))
