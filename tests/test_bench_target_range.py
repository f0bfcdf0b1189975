"""benchmarks/bench_target_range.py renders the default scenario's camera and finds the target."""


def test_the_target_is_identified_at_2_m_by_the_default_scenarios_camera(benchmark_module):
    module = benchmark_module("bench_target_range")
    [(distance, found, inliers, threshold)] = module.identification(376, 240, [2.0])
    assert distance == 2.0 and found
    assert inliers >= threshold > 0
