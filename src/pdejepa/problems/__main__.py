"""``python -m pdejepa.problems``: print the table of what each problem sets (docs/problems.md)."""

from pdejepa.problem import problem_table

print(problem_table())
