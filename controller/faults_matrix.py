"""Entry point kept for ``python -m controller.faults_matrix``: the fault-injection matrix lives in
``controller.bench.faults_matrix``."""
from controller.bench.faults_matrix import render_markdown

if __name__ == "__main__":
    print(render_markdown(), end="")
