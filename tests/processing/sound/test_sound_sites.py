"""Site kinds from the shipped map."""

import pytest

from formats.sitemap import builtin_site_map
from processing.sound import NEEDS_DB, SiteKind, site_kind


def test_every_default_site_has_a_kind() -> None:
    kinds = {s.name: site_kind(s.name, s.groups) for s in builtin_site_map().sites}
    assert kinds["mitral"] is kinds["tricuspid"] is SiteKind.S1_VALVE
    assert kinds["aortic"] is kinds["pulmonary"] is SiteKind.S2_VALVE
    assert kinds["erb"] is SiteKind.CARDIAC
    assert {k for n, k in kinds.items() if n.startswith("lung")} == {SiteKind.LUNG}
    assert set(NEEDS_DB) == set(SiteKind)


def test_site_without_expectation_is_refused() -> None:
    with pytest.raises(ValueError, match="cardiac or lung group"):
        site_kind("navel", ("landmark",))
