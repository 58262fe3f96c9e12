"""The transfer measures on hand-made accuracy matrices, worked out by hand."""

import numpy as np
import pytest

from semial.continual.transfer import transfer_measures

# rows: pre-trained, after deployment 0, 1, 2; columns: worlds 0, 1, 2
R = np.array(
    [
        [0.30, 0.20, 0.10],
        [0.60, 0.30, 0.15],
        [0.50, 0.70, 0.25],
        [0.40, 0.65, 0.80],
    ]
)


def test_the_measures_of_a_three_world_sequence():
    m = transfer_measures(R)
    assert m.average_accuracy == pytest.approx((0.40 + 0.65 + 0.80) / 3)
    # world 0 fell from 0.60 to 0.40, world 1 from 0.70 to 0.65
    assert m.backward_transfer == pytest.approx((-0.20 - 0.05) / 2)
    # before it was flown, world 1 scored 0.30 (pre-trained 0.20), world 2 0.25 (0.10)
    assert m.forward_transfer == pytest.approx((0.10 + 0.15) / 2)
    # the best score after learning minus the final one: 0.60 - 0.40, 0.70 - 0.65
    assert m.forgetting == pytest.approx((0.20, 0.05))
    assert m.mean_forgetting == pytest.approx(0.125)


def test_no_forgetting_and_no_transfer():
    # every world keeps what it learnt, and nothing helps a world before its deployment
    r = np.array([[0.1, 0.1], [0.5, 0.1], [0.5, 0.6]])
    m = transfer_measures(r)
    assert (m.backward_transfer, m.forward_transfer, m.forgetting) == (0.0, 0.0, (0.0,))
    # a later deployment that improves an earlier world is positive backward transfer and
    # negative forgetting (RWalk's f_j is not clipped at 0)
    m = transfer_measures(np.array([[0.1, 0.1], [0.5, 0.1], [0.7, 0.6]]))
    assert m.backward_transfer == pytest.approx(0.2) and m.forgetting == pytest.approx((-0.2,))


def test_one_deployment_has_nothing_to_transfer():
    m = transfer_measures(np.array([[0.2], [0.6]]))
    assert m.average_accuracy == 0.6
    assert np.isnan(m.backward_transfer) and np.isnan(m.forward_transfer)
    assert m.forgetting == () and np.isnan(m.mean_forgetting)


def test_a_world_not_scored_is_nan_where_it_is_read():
    r = R.copy()
    r[3, 0] = np.nan
    m = transfer_measures(r)
    assert np.isnan(m.average_accuracy) and np.isnan(m.backward_transfer)
    assert m.forward_transfer == pytest.approx(0.125)  # reads no final score


@pytest.mark.parametrize("shape", [(3, 3), (2, 3), (3,), (1, 0)])
def test_a_matrix_of_the_wrong_shape_is_refused(shape):
    with pytest.raises(ValueError, match=r"shape \(T \+ 1, T\)"):
        transfer_measures(np.zeros(shape))
