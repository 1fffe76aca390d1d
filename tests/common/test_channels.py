"""platoon_smo.common.channels: the one implementation of the detector's signal names."""

import pytest

from platoon_smo.common.channels import channel_names, delta_names, paper_channel_names

TABLE1 = ("gap", "rel_speed", "v", "a")


@pytest.mark.parametrize("y1, y2", [([2], [1, 3, 4]), ([1, 2], [4, 3]), ([2, 1, 3, 4], [])])
def test_channel_names_name_y1_plain_and_y2_filtered(y1, y2):
    names = channel_names(TABLE1, y1, y2)
    assert names[:len(y1)] == [TABLE1[j - 1] for j in y1]
    assert names[len(y1):] == ["z_" + TABLE1[j - 1] for j in y2]
    assert paper_channel_names(y1, y2) == [f"y~({j})" for j in y1] + [f"z_{j}" for j in y2]
    assert delta_names(TABLE1, y2) == ["Delta_u"] + ["Delta_" + TABLE1[j - 1] for j in y2]


def test_the_campaign_and_proofs_names_are_the_shared_ones():
    """The names the campaign's margins and the trust proofs print come from channel_names."""
    from platoon_smo.campaign.stats import channel_names as campaign_names

    assert campaign_names("2134:3") == channel_names(TABLE1, [2], [1, 3, 4]) == ["rel_speed", "z_gap", "z_v", "z_a"]
    assert campaign_names("1234:0") == list(TABLE1)
