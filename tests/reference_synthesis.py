"""Brute-force reference for the synthesis tests: explicit products and textbook Zielonka.

Everything here is deliberately naive and independent of ``stochabs_nb.synthesis``:

- :func:`ref_initial_winning` translates the formula itself with Spot into a *transition-based*
  deterministic parity automaton of whatever parity kind Spot picks, evaluates edge guards by
  walking the guard formula (``spot.bdd_to_formula``), builds the explicit product game with the
  textbook "pre-read" convention (vertex ``(x, q)`` reads ``x`` on leaving) and solves it with a
  recursive set-based Zielonka.
- :func:`ref_winning_on_arrays` solves the product of given automaton arrays (the package's
  convention: ``(q, x)`` after the update) with the same explicit solver.
- :func:`check_strategy` verifies that a strategy wins from every winning pair: closure of the
  winning region under the strategy and no reachable cycle whose minimal priority is odd.
"""

from __future__ import annotations

import sys
from collections import deque

import numpy as np

sys.setrecursionlimit(100000)

SINK = ("sink",)


# ------------------------------------------------------------------------------------------
# explicit game and textbook solvers
# ------------------------------------------------------------------------------------------
class ExplicitGame:
    """A finite two-player game: ``owner[v]`` in {0, 1}, ``prio[v]`` (min-even), ``succ[v]`` (list)."""

    def __init__(self):
        self.owner, self.prio, self.succ = {}, {}, {}

    def add(self, v, owner, prio, succ):
        self.owner[v], self.prio[v], self.succ[v] = owner, prio, list(succ)

    def pred(self):
        p = {v: [] for v in self.succ}
        for v, ss in self.succ.items():
            for s in ss:
                p[s].append(v)
        return p


def attractor(game, G, target, player, pred):
    """Textbook attractor of ``target`` for ``player`` inside vertex set ``G``."""
    A = set(target) & G
    cnt = {}
    for v in G:
        if game.owner[v] != player:
            cnt[v] = sum(1 for s in game.succ[v] if s in G)
    queue = deque(A)
    while queue:
        t = queue.popleft()
        for v in pred[t]:
            if v not in G or v in A:
                continue
            if game.owner[v] == player:
                A.add(v)
                queue.append(v)
            else:
                cnt[v] -= 1
                if cnt[v] == 0:
                    A.add(v)
                    queue.append(v)
    return A


def zielonka(game, G, pred):
    """Recursive Zielonka for min-even parity; returns ``(W0, W1)``."""
    if not G:
        return set(), set()
    p = min(game.prio[v] for v in G)
    i = p % 2
    U = {v for v in G if game.prio[v] == p}
    A = attractor(game, G, U, i, pred)
    W = list(zielonka(game, G - A, pred))
    if not W[1 - i]:
        W = [set(), set()]
        W[i] = set(G)
        return W[0], W[1]
    B = attractor(game, G, W[1 - i], 1 - i, pred)
    W2 = list(zielonka(game, G - B, pred))
    W2[1 - i] = W2[1 - i] | B
    return W2[0], W2[1]


def solve(game):
    pred = game.pred()
    return zielonka(game, set(game.succ), pred)


def _posts(succ, post, x, u, M):
    if post is None:
        return [int(succ[x, u])]
    indptr, indices = post
    p = x * M + u
    return sorted(set(int(s) for s in indices[indptr[p] : indptr[p + 1]]))


# ------------------------------------------------------------------------------------------
# independent translation (transition-based, any parity kind)
# ------------------------------------------------------------------------------------------
def _eval_bool(f, true_aps):
    import spot

    k = f.kind()
    if k == spot.op_tt:
        return True
    if k == spot.op_ff:
        return False
    if k == spot.op_ap:
        return f.ap_name() in true_aps
    if k == spot.op_Not:
        return not _eval_bool(f[0], true_aps)
    if k == spot.op_And:
        return all(_eval_bool(c, true_aps) for c in f)
    if k == spot.op_Or:
        return any(_eval_bool(c, true_aps) for c in f)
    raise AssertionError(f"unexpected guard operator in {f}")


def ref_automaton(formula: str):
    """Transition-based deterministic parity automaton as Python dicts.

    Returns ``(init, step)`` where ``step(q, true_aps) -> (q', min_even_priority)``.
    """
    import spot

    f = spot.formula(formula)
    aut = spot.translate(f, "parity", "deterministic", "complete")
    ok, is_max, is_odd = aut.acc().is_parity()
    assert ok and aut.is_deterministic()
    n_sets = aut.num_sets()
    pad = n_sets + (n_sets % 2)  # even, >= n_sets
    acc_empty = aut.acc().accepting(spot.mark_t([]))
    big = 2 * pad + 4

    def prio_of(marks):
        if not marks:
            return big + (0 if acc_empty else 1)
        if not is_max:
            c = min(marks)
            return c + (1 if is_odd else 0)
        c = max(marks)
        return (pad - c) + (1 if is_odd else 0)

    edges = {}
    d = aut.get_dict()
    for s in range(aut.num_states()):
        edges[s] = [(spot.bdd_to_formula(e.cond, d), e.dst, prio_of(list(e.acc.sets()))) for e in aut.out(s)]
    # sanity: the priority mapping agrees with Spot's acceptance on single marks
    for c in range(n_sets):
        assert aut.acc().accepting(spot.mark_t([c])) == (prio_of([c]) % 2 == 0)

    def step(q, true_aps):
        hits = [(dst, pr) for g, dst, pr in edges[q] if _eval_bool(g, true_aps)]
        assert len(hits) == 1, (q, true_aps, hits)
        return hits[0]

    return aut.get_init_state_number(), step


def ref_initial_winning(succ, post, label_masks: dict, formula: str):
    """Winning initial states of ``formula`` on an explicit model, fully independent.

    Parameters
    ----------
    succ : (N, M) int array (nearest successors, -1 = sink)
    post : None (deterministic semantics) or ``(indptr, indices)`` (game semantics, -1 = sink)
    label_masks : {ap: bool (N,)}
    formula : str

    Returns
    -------
    bool (N,): the run starting at x (automaton in its initial state) is won by the controller.
    """
    N, M = succ.shape
    init, step = ref_automaton(formula)
    aps_at = [frozenset(a for a, m in label_masks.items() if m[x]) for x in range(N)]
    game = ExplicitGame()
    game.add(SINK, 0, 1, [SINK])
    todo = deque((x, init) for x in range(N))
    seen = set(todo)
    while todo:
        x, q = todo.popleft()
        q2, pr = step(q, aps_at[x])
        succs = []
        for u in range(M):
            w = ("w", x, q, u)
            targets = []
            for xs in _posts(succ, post, x, u, M):
                if xs < 0:
                    targets.append(SINK)
                else:
                    targets.append((xs, q2))
                    if (xs, q2) not in seen:
                        seen.add((xs, q2))
                        todo.append((xs, q2))
            game.add(w, 1, 10**6, targets)
            succs.append(w)
        game.add((x, q), 0, pr, succs)
    W0, _ = solve(game)
    return np.array([(x, init) in W0 for x in range(N)])


# ------------------------------------------------------------------------------------------
# product of given automaton arrays (the package's convention)
# ------------------------------------------------------------------------------------------
def ref_winning_on_arrays(succ, post, letter, delta, priority):
    """Winning pairs ``(q, x)`` (after the update) of the explicit product with given arrays.

    Returns bool (n_aut, N); pairs that cannot occur after an update are False.
    """
    N, M = succ.shape
    A = delta.shape[0]
    consistent = np.zeros((A, N), bool)
    for x in range(N):
        for q in range(A):
            d = delta[q, letter[x]]
            if d >= 0:
                consistent[d, x] = True
    game = ExplicitGame()
    game.add(SINK, 0, 1, [SINK])
    for q in range(A):
        for x in range(N):
            if not consistent[q, x]:
                continue
            succs = []
            for u in range(M):
                targets = []
                for xs in _posts(succ, post, x, u, M):
                    if xs < 0 or delta[q, letter[xs]] < 0:
                        targets.append(SINK)
                    else:
                        targets.append((int(delta[q, letter[xs]]), xs))
                game.add(("w", q, x, u), 1, 10**6, targets)
                succs.append(("w", q, x, u))
            game.add((q, x), 0, int(priority[q]), succs)
    W0, _ = solve(game)
    out = np.zeros((A, N), bool)
    for v in W0:
        if len(v) == 2:
            out[v[0], v[1]] = True
    return out


def check_strategy(succ, post, letter, delta, priority, strategy, winning):
    """Return a list of problems (empty = the strategy wins from every winning pair).

    Checks: every winning pair has an input; every successor under the strategy is a winning
    pair (never the sink); no cycle of the strategy graph on the winning pairs has an odd
    minimal priority.
    """
    N, M = succ.shape
    A = delta.shape[0]
    problems = []
    nodes = [(q, x) for q in range(A) for x in range(N) if winning[q, x]]
    edges = {}
    for q, x in nodes:
        u = int(strategy[q, x])
        if u < 0 or u >= M:
            problems.append(f"no input at winning pair {(q, x)}")
            continue
        out = []
        for xs in _posts(succ, post, x, u, M):
            if xs < 0:
                problems.append(f"strategy at {(q, x)} can reach the sink")
                continue
            q2 = int(delta[q, letter[xs]])
            if q2 < 0 or not winning[q2, xs]:
                problems.append(f"strategy at {(q, x)} leaves the winning region to {(q2, xs)}")
                continue
            out.append((q2, xs))
        edges[(q, x)] = out
    if problems:
        return problems
    for v in edges:
        p = int(priority[v[0]])
        if p % 2 == 0:
            continue
        # a cycle through v inside the vertices of priority >= p?
        seen = set()
        stack = [s for s in edges[v] if priority[s[0]] >= p]
        while stack:
            s = stack.pop()
            if s == v:
                problems.append(f"odd cycle (min priority {p}) through {v}")
                break
            if s in seen:
                continue
            seen.add(s)
            stack.extend(t for t in edges[s] if priority[t[0]] >= p)
    return problems


# ------------------------------------------------------------------------------------------
# the full letter enumeration (the package's table before it handled occurring letters only)
# ------------------------------------------------------------------------------------------
def ref_full_table(formula: str, aps):
    """``(delta, init, priority)`` of the state-based min-even automaton over all ``2**len(aps)`` letters.

    The enumeration ``synthesize`` used before it evaluated conditions on occurring letters only: one
    BDD conjunction per edge and letter (``e.cond & cube(letter) != bddfalse``), the rejecting sink
    found on the table (a state that loops on every letter with an odd priority), priorities
    compressed the same way.  Slow (``O(edges * 2**k)`` BDD operations in Python): small ``k`` only.
    """
    import buddy
    import spot

    f = spot.formula(formula)
    aps = tuple(aps)
    aut = spot.translate(f, "parity min even", "deterministic", "complete", "colored", "state-based")
    n_sets, n = aut.num_sets(), aut.num_states()
    prio = np.empty(n, np.int64)
    for s in range(n):
        cols = set()
        for e in aut.out(s):
            cols |= set(e.acc.sets())
        prio[s] = min(cols) if cols else n_sets
    d = aut.get_dict()
    var_of = {a.ap_name(): d.varnum(a) for a in aut.ap()}
    L = 1 << len(aps)
    cubes = []
    for letter in range(L):
        c = buddy.bddtrue
        for j, ap in enumerate(aps):
            if ap in var_of:
                v = var_of[ap]
                c = c & (buddy.bdd_ithvar(v) if (letter >> j) & 1 else buddy.bdd_nithvar(v))
        cubes.append(c)
    delta = np.full((n, L), -1, np.int64)
    for s in range(n):
        for e in aut.out(s):
            for letter in range(L):
                if delta[s, letter] < 0 and (e.cond & cubes[letter]) != buddy.bddfalse:
                    delta[s, letter] = e.dst
    assert np.all(delta >= 0)
    init = int(aut.get_init_state_number())
    sink = np.array([np.all(delta[s] == s) and prio[s] % 2 == 1 for s in range(n)])
    keep = np.array([s == init for s in range(n)]) if sink[init] else ~sink
    new = np.full(n, -1, np.int64)
    new[keep] = np.arange(int(keep.sum()))
    delta2 = np.where(delta >= 0, new[np.maximum(delta, 0)], -1)[keep].astype(np.int32)
    vals = sorted(set(int(p) for p in prio[keep]))
    remap, cur = {}, None
    for v in vals:
        cur = v % 2 if cur is None else (cur + 1 if (v % 2) != (cur % 2) else cur)
        remap[v] = cur
    return delta2, int(new[init]), np.array([remap[int(p)] for p in prio[keep]], np.int32)
