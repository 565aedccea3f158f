"""The reliability tests use the ROS tests' fixtures: policy bundles, the probe, the node launcher."""

from ros.conftest import bundle_path, ppo_bundle, probe, stack, trained_bundle  # noqa: F401


def pytest_configure(config):
    config.addinivalue_line("markers", "probe_topics(*topics): the topics the probe fixture records")
