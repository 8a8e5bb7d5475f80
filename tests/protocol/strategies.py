"""Hypothesis strategies for protocol messages, from the schema."""

from hypothesis import strategies as st
from tensegrity.link.codec import SPECS_BY_NAME
from tensegrity_protocol import schema


def raw_fields(name):
    entry = schema.BY_NAME[name]
    fields = {f[0]: st.integers(f[3], f[4]) for f in entry[3]}
    if entry[4] is not None:
        tname, max_len, kind = entry[4]
        alphabet = (
            st.characters(max_codepoint=127)
            if kind == "ascii"
            else st.characters(blacklist_categories=("Cs",))
        )
        fields[tname] = st.text(alphabet, max_size=max_len // 4 if kind == "utf8" else max_len)
    return st.fixed_dictionaries(fields)


@st.composite
def messages(draw, names=tuple(SPECS_BY_NAME)):
    name = draw(st.sampled_from(names))
    return name, draw(st.integers(0, 255)), draw(raw_fields(name))
