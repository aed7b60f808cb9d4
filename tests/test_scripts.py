"""The runnable scripts of ``systems/`` and ``trajopt/``: each parses its command line (``--help``
exits 0 without running anything), and the eigenvalue script's differencing is exact on a
linear field."""

import importlib.util
import subprocess
import sys
import unittest
from pathlib import Path

import numpy as np

ROOT = Path(__file__).parents[1]
SCRIPTS = sorted((ROOT / "systems").glob("*.py")) + sorted((ROOT / "trajopt").glob("*.py"))


def load_script(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class ScriptsTest(unittest.TestCase):
    def test_every_script_answers_help(self):
        self.assertGreater(len(SCRIPTS), 5)
        for path in SCRIPTS:
            with self.subTest(script=path.name):
                run = subprocess.run([sys.executable, str(path), "--help"], capture_output=True, text=True, timeout=120)
                self.assertEqual(run.returncode, 0, run.stderr)
                self.assertIn("usage:", run.stdout)

    def test_the_eigenvalues_of_a_linear_field(self):
        """Central differences of x ↦ A x are A itself, so the script returns A's eigenvalues with
        the largest real parts, in that order."""
        script = load_script(ROOT / "trajopt" / "closed_loop_eigenvalues.py")
        A = np.random.default_rng(3).normal(size=(6, 6))
        found = script.largest_eigenvalues(lambda x, domain, t: A @ x, np.ones(6), "rhs", 0.0, count=3)
        expected = sorted(np.linalg.eigvals(A), key=lambda z: -z.real)[:3]
        np.testing.assert_allclose(found, expected, atol=1e-6)
        self.assertTrue(all(a.real >= b.real for a, b in zip(found, found[1:])))


if __name__ == "__main__":
    unittest.main()
