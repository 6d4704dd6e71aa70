"""Fixtures of the in-process parameter tests."""
from __future__ import annotations

import pytest
import rclpy


@pytest.fixture
def context(ros_domain):
    """An rclpy context on the test's own domain, for nodes created in this process."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    yield ctx
    rclpy.shutdown(context=ctx)
