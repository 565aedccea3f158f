"""Stage-2 losses, eqs. (4) and (5) of the paper, with L1 = mean absolute error.

loss_pre = |p - p_hat| + alpha |p - p_hat'| + beta |p_hat - p_hat'|     (4)  trains the predictor
loss_stu = |z - z_hat'| + gamma |p_hat - p_hat'|                         (5)  trains the student
p_hat = predictor(z) (teacher latent), p_hat' = predictor(z_hat') (student latent).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def predictor_loss(
    p_real: torch.Tensor,
    p_hat_teacher: torch.Tensor,
    p_hat_student: torch.Tensor,
    alpha: float = 0.2,
    beta: float = 0.2,
) -> torch.Tensor:
    """Eq. (4)."""
    return (
        F.l1_loss(p_hat_teacher, p_real)
        + alpha * F.l1_loss(p_hat_student, p_real)
        + beta * F.l1_loss(p_hat_student, p_hat_teacher)
    )


def student_loss(
    z_teacher: torch.Tensor,
    z_student: torch.Tensor,
    p_hat_teacher: torch.Tensor,
    p_hat_student: torch.Tensor,
    gamma: float = 0.2,
) -> torch.Tensor:
    """Eq. (5). ``gamma = 0`` is the "w/o Re" ablation (latent loss alone)."""
    return F.l1_loss(z_student, z_teacher) + gamma * F.l1_loss(p_hat_student, p_hat_teacher)
