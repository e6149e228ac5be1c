"""``python -m doa.bench``: the benchmarks (the same as ``doa bench``)."""

from doa.bench.run import main

main()
