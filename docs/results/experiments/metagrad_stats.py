"""Meta-gradient and entropy statistics of a FOMAML run: python metagrad_stats.py METRICS.jsonl"""
import json
import sys

rows = [json.loads(line) for line in open(sys.argv[1])]
it = [r for r in rows if "meta_grad_norm" in r]
g = sorted(r["meta_grad_norm"] for r in it)
n = len(g)
print(f"{n} meta-iterations; first five norms {[round(r['meta_grad_norm'], 2) for r in it[:5]]}")
print(f"median norm {g[n // 2]:.5f}; below 0.01 in {100 * sum(x < 0.01 for x in g) / n:.1f} %")
print(f"mean entropy after the inner loop {sum(r['entropy'] for r in it) / n:.4f} nats")
print(f"mean entropy of phi, last 100 {sum(r['before_entropy'] for r in it[-100:]) / 100:.3f}")
