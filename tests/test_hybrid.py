"""The hybrid system of paper §II as data: the six-domain cycle of DESIGN §4, a user-declared
cycle, and the validation of malformed ones."""

import json
import unittest

from hzd_drake.hybrid import (
    Domain,
    Edge,
    Guard,
    HybridSystem,
    HybridSystemError,
    describe_hybrid,
    six_domain_walk,
)

DESIGN_TABLE = {  # DESIGN §4: domain -> (contacts, guard, reset, next)
    "rhs": ({"rh", "lt"}, "height(rt) = 0", "impact", "rts"),
    "rts": ({"rh", "rt"}, "normal_force(rh) = 0", "identity", "rhl"),
    "rhl": ({"rt"}, "height(lh) = 0", "impact", "lhs"),
    "lhs": ({"rt", "lh"}, "height(lt) = 0", "impact", "lts"),
    "lts": ({"lh", "lt"}, "normal_force(lh) = 0", "identity", "lhl"),
    "lhl": ({"lt"}, "height(rh) = 0", "impact", "rhs"),
}


def flat_foot_walk() -> HybridSystem:
    """What a user writes for a two-domain flat-foot walk: no library code involved."""
    return HybridSystem(
        [Domain("right_stance", ("rh", "rt")), Domain("left_stance", ("lh", "lt"))],
        [
            Edge("right_stance", "left_stance", Guard("height", "lh"), "impact"),
            Edge("left_stance", "right_stance", Guard("height", "rh"), "impact"),
        ],
    )


class SixDomainWalkTest(unittest.TestCase):
    def setUp(self):
        self.system = six_domain_walk()

    def test_six_domains_and_edges_in_cycle_order(self):
        self.assertEqual(len(self.system.domains), 6)
        self.assertEqual(len(self.system.edges), 6)
        self.assertEqual(self.system.cycle(), ["rhs", "rts", "rhl", "lhs", "lts", "lhl"])
        self.assertEqual(self.system.cycle("lhs")[:3], ["lhs", "lts", "lhl"])

    def test_contacts_guards_resets_match_design_table(self):
        for name, (contacts, guard, reset, after) in DESIGN_TABLE.items():
            edge = self.system.outgoing(name)
            self.assertEqual(set(self.system.domain(name).contacts), contacts, name)
            self.assertEqual((edge.guard.describe(), edge.reset, edge.target), (guard, reset, after), name)

    def test_rts_outputs_differ_from_the_other_domains(self):
        self.assertEqual(self.system.domain("rts").outputs[0], "v_rhip")
        self.assertEqual(self.system.domain("rts").outputs[-1], "theta_pk")
        self.assertEqual(self.system.domain("rhs").outputs[-2:], ("theta_pk", "theta_pa"))
        self.assertEqual(self.system.domain("lhs").outputs,
                         ("theta_lh", "theta_lk", "theta_la", "theta_rh", "theta_pk", "theta_pa"))
        self.assertNotIn("theta_pa", self.system.domain("rts").outputs)
        # the phases every consumer computes (phase.py): the clock in rhs, lhs, lts and lhl
        self.assertEqual({d.name for d in self.system.domains if d.phase_variable == "time"},
                         {"rhs", "lhs", "lts", "lhl"})

    def test_describe_is_json_with_domains_and_edges(self):
        described = json.loads(json.dumps(describe_hybrid(self.system)))
        self.assertEqual([d["name"] for d in described["domains"]], self.system.cycle())
        self.assertEqual(described["domains"][0]["contacts"], ["rh", "lt"])
        self.assertEqual(len(described["domains"][0]["actuated"]), 6)
        first = described["edges"][0]
        self.assertEqual((first["from"], first["to"], first["reset"]), ("rhs", "rts", "impact"))
        self.assertEqual(first["guard"], {"kind": "height", "point": "rt", "text": "height(rt) = 0"})


class UserDeclaredSystemTest(unittest.TestCase):
    def test_two_domain_flat_foot_walk(self):
        system = flat_foot_walk()
        self.assertEqual(system.cycle(), ["right_stance", "left_stance"])
        self.assertEqual(system.outgoing("left_stance").guard, Guard("height", "rh"))
        self.assertEqual(len(describe_hybrid(system)["edges"]), 2)


class InvalidSystemTest(unittest.TestCase):
    A, B, C = Domain("a", ("rh",)), Domain("b", ("lh",)), Domain("c", ("rt",))

    def assertRejected(self, fragment, domains, edges):
        with self.assertRaises(HybridSystemError) as caught:
            HybridSystem(domains, edges)
        self.assertIn(fragment, str(caught.exception))

    def strike(self, source, target, point):
        return Edge(source, target, Guard("height", point), "impact")

    def test_missing_outgoing_edge(self):
        self.assertRejected("without an outgoing edge: ['b']", [self.A, self.B], [self.strike("a", "b", "lh")])

    def test_two_outgoing_edges(self):
        edges = [self.strike("a", "b", "lh"), self.strike("a", "c", "rt"), self.strike("b", "a", "rh")]
        self.assertRejected("more than one outgoing edge", [self.A, self.B, self.C], edges)

    def test_two_disjoint_cycles(self):
        d = Domain("d", ("rh",))
        edges = [self.strike("a", "b", "lh"), self.strike("b", "a", "rh"),
                 self.strike("c", "d", "rh"), self.strike("d", "c", "rt")]
        self.assertRejected("leaves out ['c', 'd']", [self.A, self.B, self.C, d], edges)

    def test_cycle_that_does_not_return_to_start(self):
        edges = [self.strike("a", "b", "lh"), self.strike("b", "c", "rt"), self.strike("c", "b", "lh")]
        self.assertRejected("do not form one directed cycle", [self.A, self.B, self.C], edges)

    def test_unknown_domain_and_point(self):
        self.assertRejected("unknown domain 'z'", [self.A], [self.strike("a", "z", "lh")])
        self.assertRejected("distinct points", [Domain("a", ("knee",))], [])

    def test_strike_of_a_point_already_in_contact(self):
        edges = [self.strike("a", "b", "rh"), self.strike("b", "a", "rh")]
        self.assertRejected("height(rh) must strike", [self.A, Domain("b", ("rh", "lh"))], edges)

    def test_lift_must_release_its_contact_without_impact(self):
        lift = Edge("a", "b", Guard("normal_force", "rh"), "impact")
        self.assertRejected("needs reset 'identity'", [self.A, self.B], [lift, self.strike("b", "a", "rh")])
        adds = Edge("a", "b", Guard("normal_force", "rh"), "identity")
        self.assertRejected("add none", [self.A, self.B], [adds, self.strike("b", "a", "rh")])

    def test_duplicate_domain_names(self):
        self.assertRejected("unique", [self.A, Domain("a", ("lh",))], [])


if __name__ == "__main__":
    unittest.main()
