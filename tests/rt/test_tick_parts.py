"""rt-bench --parts: every part of the tick is timed on the loop's own data (no speed is asserted)."""

import json

from rt import tick_parts
from rt.bench import main as bench_main


def test_every_part_is_timed_on_replayed_frames_that_reproduce_the_loop():
    # measure() first replays the recorded run through the rig PC's loop and refuses to time anything
    # unless its self-sensed displacement equals the sim loop's bit for bit
    results = tick_parts.measure(ticks=2000, rounds=1)
    assert set(results) == set(tick_parts.PARTS)
    assert all(len(values) == 1 and values[0] > 0 for values in results.values())
    table = tick_parts.table(results)
    assert table.count("\n") == len(tick_parts.PARTS) + 3  # header, rule, the parts, glue, the sum


def test_rt_bench_parts_writes_its_own_section_and_refuses_flags_of_the_other_mode(tmp_path, capsys):
    markdown, numbers = tmp_path / "BENCHMARKS.md", tmp_path / "parts.json"
    assert bench_main(["--parts", "--ticks", "2000", "--rounds", "1", "--write", str(markdown),
                       "--json", str(numbers)]) == 0
    assert "<!-- rt-bench-parts:begin -->" in markdown.read_text() and "| whole tick |" in markdown.read_text()
    assert set(json.loads(numbers.read_text())) == set(tick_parts.PARTS)
    assert bench_main(["--parts", "--duration", "5"]) == 2
    assert bench_main(["--ticks", "2000"]) == 2
    assert bench_main(["--parts", "--ticks", "10"]) == 2
    assert "--duration has no effect with --parts" in capsys.readouterr().err
