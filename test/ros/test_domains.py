"""Domain reservations (:mod:`viscobeam_ros.ros.domains`): exclusive across holders, loopback
only, compatible with domain_coordinator's port scheme.  No rclpy."""

import random
import socket

import pytest

from viscobeam_ros.ros.domains import (DOMAIN_IDS, LOOPBACK, PORT_BASE, NoFreeDomainError,
                                       reserve_domain)


def test_reservations_are_exclusive_until_released():
    held = [reserve_domain(candidates=range(1, 4)) for _ in range(3)]
    try:
        assert sorted(r.domain for r in held) == [1, 2, 3]
        with pytest.raises(NoFreeDomainError):
            reserve_domain(candidates=range(1, 4))
    finally:
        for r in held:
            r.release()
    with reserve_domain(candidates=[2]) as again:  # released ids are free again
        assert again.domain == 2


def test_a_wildcard_holder_of_the_port_excludes_the_id():
    # domain_coordinator binds ('', PORT_BASE + id): our loopback bind must then fail
    other = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        other.bind(("", PORT_BASE + 7))
        with reserve_domain(candidates=[7, 8]) as reservation:
            assert reservation.domain == 8
    finally:
        other.close()


def test_reservation_binds_loopback_only_and_stays_in_range():
    with reserve_domain(rng=random.Random(1)) as reservation:
        assert reservation.domain in DOMAIN_IDS
        assert reservation._socket.getsockname() == (LOOPBACK, PORT_BASE + reservation.domain)


def test_excluded_ids_are_never_handed_out():
    with reserve_domain(exclude=[5], candidates=[5, 6]) as reservation:
        assert reservation.domain == 6
