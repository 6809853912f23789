"""Domain reservations (:mod:`viscobeam_ros.ros.domains`): exclusive across holders, loopback
only, compatible with domain_coordinator's port scheme.  No rclpy.

Other test runs on this machine reserve ids too, so every test works on ids it reserved
itself first (and releases them only just before it needs them free).
"""

import random
import socket

import pytest

from viscobeam_ros.ros.domains import (DOMAIN_IDS, LOOPBACK, PORT_BASE, NoFreeDomainError,
                                       reserve_domain)


def _free_ids(count):
    """``count`` ids free right now (reserved, then released)."""
    held = [reserve_domain() for _ in range(count)]
    ids = [r.domain for r in held]
    for r in held:
        r.release()
    return ids


def test_reservations_are_exclusive_until_released():
    held = [reserve_domain() for _ in range(3)]
    ids = [r.domain for r in held]
    try:
        assert len(set(ids)) == 3
        with pytest.raises(NoFreeDomainError):
            reserve_domain(candidates=ids)      # every candidate is held by us
    finally:
        for r in held:
            r.release()
    with reserve_domain(candidates=ids[:1]) as again:  # a released id is free again
        assert again.domain == ids[0]


def test_a_wildcard_holder_of_the_port_excludes_the_id():
    # domain_coordinator binds ('', PORT_BASE + id): our loopback bind must then fail
    (domain,) = _free_ids(1)
    other = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        other.bind(("", PORT_BASE + domain))
        with pytest.raises(NoFreeDomainError):
            reserve_domain(candidates=[domain])
    finally:
        other.close()


def test_reservation_binds_loopback_only_and_stays_in_range():
    with reserve_domain(rng=random.Random(1)) as reservation:
        assert reservation.domain in DOMAIN_IDS
        assert reservation._socket.getsockname() == (LOOPBACK, PORT_BASE + reservation.domain)


def test_excluded_ids_are_never_handed_out():
    first, second = _free_ids(2)
    with reserve_domain(exclude=[first], candidates=[first, second]) as reservation:
        assert reservation.domain == second
