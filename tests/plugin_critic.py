"""A plugin for ``experiments.mujoco --plugin``: registers ``ppo_unclipped_v``, PPO whose critic V is
trained with the unclipped value loss 1/2 mean (V - R)^2 whatever ``clip_vloss`` says."""
from rvf_tabular.deep.algos import register_critic
from rvf_tabular.deep.critics import MLPCritic
from rvf_tabular.deep.losses import clipped_value_loss


class UnclippedCritic(MLPCritic):
    """``critics.MLPCritic`` with the value loss never clipped."""

    def value_loss_and_grad(self, ro, idx, obs_mb, ret_mb, pred_old_mb, cfg, scale: float):
        out, hs = self.v.forward(obs_mb)
        loss, dv = clipped_value_loss(out[:, 0], pred_old_mb, ret_mb, cfg.clip_coef, clip_vloss=False)
        self.v.backward(hs, dv[:, None], scale=scale)
        return loss


register_critic("ppo_unclipped_v", UnclippedCritic, summary="PPO with an unclipped value loss (a test plugin)")
