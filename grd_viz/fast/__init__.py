"""The optional speed layer: the same updates as :mod:`grd_viz.model`'s autograd forms, faster.

- ``sac_grads``   SAC's update with hand-written gradients.
- ``grd_grads``   GRD's generative model step with hand-written gradients.
- ``compiling``   both through ``torch.compile``, with a one-line fallback to eager; ``HAND_GRADS``,
                  the one switch back to the autograd reference.
- ``gemm``        their matrix products, through oneDNN on the CPU where it is the faster kernel.
- ``optim``       one fused Adam step over several torch Adam optimizers.
- ``perf``        allocator settings that keep activation buffers between updates.
"""
