"""A tokenizer and recursive-descent parser for the RTAMT-style text syntax (docs/semantics.md §2).

Precedence, loosest first: ``implies`` (right-associative), ``or``, ``and``,
``until``/``since`` (left-associative), then the unary operators (``not`` and the
four prefix temporal operators), then atoms (``true``, ``false``, a predicate, a
parenthesised formula). ``eventually[0,15](v>0.5) and always[0,20](z>0.7)`` is a
top-level conjunction.

A ``(`` at the start of an atom may open a parenthesised formula or the first
arithmetic sub-expression of a predicate (``(x + 1) > 2``): the parser tries the
predicate reading first and backtracks; when both fail it reports the error that
got furthest into the text.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Callable, NoReturn, Optional

from jaxstl import syntax as S

__all__ = ["ParseError", "parse"]


class ParseError(ValueError):
    """A malformed formula; ``position`` is the 0-based character offset."""

    def __init__(self, message: str, text: str, position: int):
        self.message = message
        self.text = text
        self.position = position
        super().__init__(f"{message} at position {position}\n  {text}\n  {' ' * position}^")


KEYWORDS = {
    "true", "false", "not", "and", "or", "implies",
    "eventually", "always", "until", "once", "historically", "since", "abs",
}
UNARY_TEMPORAL = {"eventually": S.Eventually, "always": S.Always,
                  "once": S.Once, "historically": S.Historically}
BINARY_TEMPORAL = {"until": S.Until, "since": S.Since}

# RTAMT tokens we deliberately do not accept, with what to write instead.
RTAMT_WORDS = {
    "F": "eventually[a,b]", "G": "always[a,b]", "U": "until[a,b]",
    "O": "once[a,b]", "H": "historically[a,b]", "S": "since[a,b]",
    "prev": "a window such as once[1,1]", "next": "a window such as eventually[1,1]",
    "xor": "(p and not q) or (not p and q)", "iff": "(p implies q) and (q implies p)",
    "rise": None, "fall": None,
}
RTAMT_SYMBOLS = {"&": "and", "|": "or", "!": "not", "->": "implies",
                 "==": None, "!=": None, "=": None, "~": "not", "&&": "and", "||": "or"}

_TOKEN_RE = re.compile(
    r"""
    (?P<ws>\s+)
  | (?P<number>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op><=|>=|->|==|!=|&&|\|\||[-+*/<>()\[\],:&|!~=])
    """,
    re.VERBOSE,
)


@dataclasses.dataclass(frozen=True)
class Token:
    kind: str  # "number", "name", "op", "end"
    text: str
    pos: int


def tokenize(text: str) -> list[Token]:
    tokens: list[Token] = []
    pos = 0
    while pos < len(text):
        m = _TOKEN_RE.match(text, pos)
        if m is None:
            raise ParseError(f"unexpected character {text[pos]!r}", text, pos)
        kind = m.lastgroup
        if kind != "ws":
            tokens.append(Token(kind, m.group(), pos))
        pos = m.end()
    tokens.append(Token("end", "", len(text)))
    return tokens


class _Parser:
    def __init__(self, text: str):
        self.text = text
        self.tokens = tokenize(text)
        self.i = 0
        self.furthest: Optional[ParseError] = None

    # -- helpers ---------------------------------------------------------
    @property
    def tok(self) -> Token:
        return self.tokens[self.i]

    def fail(self, message: str, tok: Optional[Token] = None) -> NoReturn:
        tok = tok or self.tok
        err = ParseError(message, self.text, tok.pos)
        if self.furthest is None or err.position >= self.furthest.position:
            self.furthest = err
        raise err

    def describe(self, tok: Token) -> str:
        return "the end of the formula" if tok.kind == "end" else repr(tok.text)

    def expect(self, text: str, what: str = "") -> Token:
        if self.tok.text != text or self.tok.kind not in ("op", "name"):
            self.fail(f"expected {what or repr(text)}, found {self.describe(self.tok)}")
        tok = self.tok
        self.i += 1
        return tok

    def at(self, text: str) -> bool:
        return self.tok.kind in ("op", "name") and self.tok.text == text

    def reject_rtamt(self, tok: Token) -> None:
        if tok.kind == "op" and tok.text in RTAMT_SYMBOLS:
            hint = RTAMT_SYMBOLS[tok.text]
            self.fail(f"{tok.text!r} is not part of this grammar"
                      + (f"; write '{hint}'" if hint else ""), tok)
        if tok.kind == "name" and tok.text in RTAMT_WORDS:
            hint = RTAMT_WORDS[tok.text]
            self.fail(f"{tok.text!r} is RTAMT syntax that this grammar does not accept"
                      + (f"; write {hint}" if hint else ""), tok)

    def attempt(self, rule: Callable):
        """Run ``rule``; on failure restore the position and return None."""
        start = self.i
        try:
            return rule()
        except ParseError:
            self.i = start
            return None

    # -- formulas ----------------------------------------------------------
    def parse(self) -> S.Formula:
        if self.tok.kind == "end":
            self.fail("empty formula")
        phi = self.implies()
        if self.tok.kind != "end":
            self.reject_rtamt(self.tok)
            self.fail(f"unexpected {self.describe(self.tok)} after a complete formula")
        return phi

    def implies(self) -> S.Formula:
        lhs = self.disjunction()
        if self.at("implies"):
            self.i += 1
            return S.Implies(lhs, self.implies())  # right-associative
        return lhs

    def disjunction(self) -> S.Formula:
        parts = [self.conjunction()]
        while self.at("or"):
            self.i += 1
            parts.append(self.conjunction())
        return parts[0] if len(parts) == 1 else S.Or(tuple(parts))

    def conjunction(self) -> S.Formula:
        parts = [self.temporal_binary()]
        while self.at("and"):
            self.i += 1
            parts.append(self.temporal_binary())
        return parts[0] if len(parts) == 1 else S.And(tuple(parts))

    def temporal_binary(self) -> S.Formula:
        lhs = self.unary()
        while self.tok.kind == "name" and self.tok.text in BINARY_TEMPORAL:
            cls = BINARY_TEMPORAL[self.tok.text]
            word = self.tok
            self.i += 1
            a, b = self.bounds(word)
            lhs = cls(lhs, self.unary(), a, b)  # left-associative
        return lhs

    def unary(self) -> S.Formula:
        tok = self.tok
        if tok.kind == "name" and tok.text == "not":
            self.i += 1
            return S.Not(self.unary())
        if tok.kind == "name" and tok.text in UNARY_TEMPORAL:
            self.i += 1
            a, b = self.bounds(tok)
            return UNARY_TEMPORAL[tok.text](self.unary(), a, b)
        return self.atom()

    def bounds(self, word: Token) -> tuple[int, int]:
        if not self.at("["):
            self.fail(f"'{word.text}' needs a bounded window such as {word.text}[0,10]; "
                      "unbounded temporal operators are not supported", word)
        self.i += 1
        a = self.bound_value()
        if not (self.at(",") or self.at(":")):
            self.fail(f"expected ',' or ':' between the bounds, found {self.describe(self.tok)}")
        self.i += 1
        b_tok = self.tok
        b = self.bound_value()
        self.expect("]", "']' to close the window")
        if b < a:
            self.fail(f"empty window [{a},{b}]: the upper bound must be >= the lower bound", b_tok)
        return a, b

    def bound_value(self) -> int:
        tok = self.tok
        if tok.kind == "op" and tok.text == "-":
            self.fail("window bounds must be non-negative integers (sample offsets)")
        if tok.kind != "number":
            self.fail(f"expected a non-negative integer bound, found {self.describe(tok)}")
        if not tok.text.isdigit():
            self.fail(f"window bounds are integer sample offsets, found {tok.text!r}")
        self.i += 1
        return int(tok.text)

    def atom(self) -> S.Formula:
        tok = self.tok
        if tok.kind == "name" and tok.text == "true":
            self.i += 1
            return S.TrueF()
        if tok.kind == "name" and tok.text == "false":
            self.i += 1
            return S.FalseF()
        if self.at("("):
            pred = self.attempt(self.predicate)
            if pred is not None:
                return pred
            start = self.i
            try:
                self.i += 1
                phi = self.implies()
                self.expect(")", "')' to close the parenthesis")
                return phi
            except ParseError:
                self.i = start
                raise self.furthest
        if tok.kind == "end":
            self.fail("expected a formula, found the end of the formula")
        self.reject_rtamt(tok)
        if tok.kind == "name" and tok.text in KEYWORDS - {"abs"}:
            self.fail(f"expected a formula, found the keyword {tok.text!r}")
        if tok.kind == "op" and tok.text not in ("-", "("):
            self.fail(f"expected a formula, found {self.describe(tok)}")
        return self.predicate()

    def predicate(self) -> S.Predicate:
        lhs = self.expr()
        tok = self.tok
        if not (tok.kind == "op" and tok.text in S.COMPARISONS):
            self.reject_rtamt(tok)
            self.fail(f"expected a comparison (<, <=, >, >=), found {self.describe(tok)}")
        self.i += 1
        rhs = self.expr()
        if self.tok.kind == "op" and self.tok.text in S.COMPARISONS:
            self.fail("comparisons do not chain; write (a < x) and (x < b)")
        return S.Predicate(lhs, tok.text, rhs)

    # -- arithmetic ----------------------------------------------------------
    def expr(self) -> S.Expr:
        left = self.term()
        while self.tok.kind == "op" and self.tok.text in ("+", "-"):
            op = self.tok.text
            self.i += 1
            left = S.BinOp(op, left, self.term())
        return left

    def term(self) -> S.Expr:
        left = self.factor()
        while self.tok.kind == "op" and self.tok.text in ("*", "/"):
            op = self.tok.text
            self.i += 1
            left = S.BinOp(op, left, self.factor())
        return left

    def factor(self) -> S.Expr:
        tok = self.tok
        if tok.kind == "op" and tok.text == "-":
            self.i += 1
            return S.negate(self.factor())
        if tok.kind == "number":
            value = float(tok.text)
            if value == float("inf"):
                self.fail(f"the number {tok.text!r} overflows a float")
            self.i += 1
            return S.Const(value)
        if tok.kind == "name":
            self.reject_rtamt(tok)
            nxt = self.tokens[self.i + 1]
            if tok.text == "abs":
                self.i += 1
                self.expect("(", "'(' after abs")
                inner = self.expr()
                self.expect(")", "')' to close abs(")
                return S.Abs(inner)
            if nxt.kind == "op" and nxt.text == "(":
                self.fail(f"unknown function {tok.text!r}; the only function is abs(...)")
            if tok.text in KEYWORDS:
                self.fail(f"expected an arithmetic expression, found the keyword {tok.text!r}")
            self.i += 1
            return S.Var(tok.text)
        if tok.kind == "op" and tok.text == "(":
            self.i += 1
            inner = self.expr()
            self.expect(")", "')' to close the parenthesis")
            return inner
        self.reject_rtamt(tok)
        self.fail(f"expected a number, a signal name or '(', found {self.describe(tok)}")


def parse(text) -> S.Formula:
    """Parse STL text into a formula tree; a formula object is returned unchanged.

    Raises :class:`ParseError` (with the position and a caret line) for malformed input.
    """
    if isinstance(text, S.Formula):
        return text
    if not isinstance(text, str):
        raise TypeError(f"parse() expects a formula or its text, got {type(text).__name__}")
    return _Parser(text).parse()


S.register_text_parser(parse)
