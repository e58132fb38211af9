"""studies/sim_design/lever_module.py: the rollout-robust training levers, on tiny exact fixtures."""

import pytest
import torch

from elastic_context.models.gnn import ECGraphNet
from elastic_context.models.sim_module import SimForceModule
from elastic_context.sim.mesh import grid_edges

import studies.sim_design.lever_module as levers

EDGES = torch.as_tensor(grid_edges(4))
STEPS = 5  # per textile


def trajectories(textiles: int = 3):
    """One-step samples of `textiles` textiles of STEPS steps: consecutive positions chain exactly."""
    generator = torch.Generator().manual_seed(0)
    positions = torch.cumsum(torch.randn(textiles, STEPS + 1, 16, 3, generator=generator, dtype=torch.float64), dim=1)
    actions = torch.randn(textiles, STEPS, 16, 4, generator=generator, dtype=torch.float64)
    inputs = torch.cat([positions[:, :-1], actions], dim=-1).reshape(-1, 16, 7)
    displacement = (positions[:, 1:] - positions[:, :-1]).reshape(-1, 16, 3)
    context = torch.randn(textiles * STEPS, 2, generator=generator, dtype=torch.float64)
    force = torch.randn(textiles * STEPS, generator=generator, dtype=torch.float64)
    return inputs, context, displacement, force


def module(**values) -> "levers.LeverModule":
    built = levers.LeverModule(ECGraphNet(2).double(), EDGES, context_dim=2, steps_per_textile=STEPS,
                               noise_seed=3, **values)
    built.fit_normalisers(*trajectories())
    return built


def test_full_correction_draws_the_same_noise_and_target_as_the_pipeline():
    batch = trajectories()
    pipeline = SimForceModule(ECGraphNet(2).double(), EDGES, context_dim=2, position_noise_m=1e-3, noise_seed=3)
    lever = module(position_noise_m=1e-3, noise_gamma=1.0)
    for ours, theirs in zip(lever.with_position_noise(batch), pipeline.with_position_noise(batch)):
        assert torch.equal(ours, theirs)


def test_gamma_corrects_that_share_of_the_noise():
    inputs, context, displacement, force = trajectories()
    noisy, _, target, _ = module(position_noise_m=1e-3, noise_gamma=0.1).with_position_noise(
        (inputs, context, displacement, force))
    noise = noisy[..., :3] - inputs[..., :3]
    assert noise.abs().max() > 0
    torch.testing.assert_close(target, displacement - 0.1 * noise)
    assert torch.equal(noisy[..., 3:], inputs[..., 3:])  # only positions are perturbed


def test_a_step_from_the_true_positions_is_the_pipeline_sample():
    lever = module()
    inputs, context, displacement, force = lever.samples
    index = torch.tensor([0, 7, 14])
    step_inputs, step_context, step_target, step_force = lever.step_batch(index, inputs[index][..., :3])
    torch.testing.assert_close(step_inputs, inputs[index])
    torch.testing.assert_close(step_target, displacement[index])
    assert torch.equal(step_context, context[index]) and torch.equal(step_force, force[index])


def test_from_drifted_positions_the_target_is_the_way_back_to_the_true_next_state():
    lever = module()
    inputs, _, displacement, _ = lever.samples
    index = torch.tensor([2])
    drifted = inputs[index][..., :3] + 0.25
    _, _, target, _ = lever.step_batch(index, drifted)
    torch.testing.assert_close(drifted + target, inputs[index][..., :3] + displacement[index])


@pytest.mark.parametrize("length", [1, 3, STEPS])
def test_windows_never_cross_into_the_next_textile(length):
    starts = module(unroll=2).window_starts(2000, length)
    step = starts % STEPS
    assert step.min() == 0 and step.max() == STEPS - length  # every start that fits, and none that does not
    assert starts.max() < 3 * STEPS


def test_pushforward_grows_from_one_step_to_k_over_the_epochs():
    lever = module(pushforward=4)
    assert [lever.unroll_at(epoch, 40) for epoch in (0, 9, 10, 19, 20, 29, 30, 39)] == [1, 1, 2, 2, 3, 3, 4, 4]
    assert module(unroll=3).unroll_at(0, 40) == 3


def test_a_one_step_window_is_the_pipeline_loss():
    lever = module(unroll=2)
    start = torch.tensor([1, 6, 13])
    pipeline_loss, _ = lever.model_step(tuple(t[start] for t in lever.samples))
    torch.testing.assert_close(lever.window_losses(start, 1)[0], pipeline_loss)


def gradient(lever, loss):
    return torch.cat([g.flatten() for g in torch.autograd.grad(loss, list(lever.network.parameters()))])


def test_pushforward_scores_the_last_step_from_its_own_rollout_without_gradient_through_it():
    lever = module(pushforward=3)
    start = torch.tensor([0, 5, 12])
    (loss,) = lever.window_losses(start, 3)
    with torch.no_grad():  # by hand: two steps of the model's own rollout from the true state
        positions = lever.samples[0][start][..., :3]
        for offset in range(2):
            step = lever.step_batch(start + offset, positions)
            positions = positions + lever.predict(step[0], step[1])[0]
    by_hand, _ = lever.model_step(lever.step_batch(start + 2, positions))
    torch.testing.assert_close(loss, by_hand)
    torch.testing.assert_close(gradient(lever, loss), gradient(lever, by_hand))


def test_an_unrolled_loss_sends_gradient_back_through_the_rollout():
    lever = module(unroll=2)
    start = torch.tensor([0, 5, 12])
    first, second = lever.window_losses(start, 2)
    positions = lever.samples[0][start][..., :3]
    step = lever.step_batch(start, positions)
    moved = (positions + lever.predict(step[0], step[1])[0]).detach()
    second_detached, _ = lever.model_step(lever.step_batch(start + 1, moved))
    torch.testing.assert_close(second, second_detached)  # the same value ...
    assert not torch.allclose(gradient(lever, second), gradient(lever, second_detached))  # ... another gradient


def test_levers_that_cannot_be_combined_or_are_out_of_range_are_refused():
    with pytest.raises(ValueError, match="separate levers"):
        module(pushforward=2, unroll=2)
    with pytest.raises(ValueError, match="noise_gamma"):
        module(noise_gamma=1.5)
