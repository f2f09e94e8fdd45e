"""The PyPI `openai` client against the simulated MLLM (sim/tests/openai_client.rs).

argv: base_url model jpeg_path prompt_path. Prints one JSON object with what
the client saw; the Rust test checks it.
"""
import base64
import json
import sys

import openai
from openai import OpenAI

base_url, model, jpeg_path, prompt_path = sys.argv[1:5]
with open(jpeg_path, "rb") as f:
    url = "data:image/jpeg;base64," + base64.b64encode(f.read()).decode()
with open(prompt_path, encoding="utf-8") as f:
    prompt = f.read()

client = OpenAI(base_url=base_url, api_key="x", timeout=30.0, max_retries=0)
out = {"models": [m.id for m in client.models.list()]}

schema = {
    "type": "object",
    "properties": {
        "point": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
        "box": {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4},
        "relation": {"type": "string", "enum": ["front", "behind", "left", "right", "above", "below", "near", "around", "inside", "between", "none"]},
        "confidence": {"type": "number", "minimum": 0, "maximum": 1},
    },
    "required": ["point", "box", "relation", "confidence"],
    "additionalProperties": False,
}
content = [
    {"type": "image_url", "image_url": {"url": url}},
    {"type": "text", "text": prompt},
]
completion = client.chat.completions.create(
    model=model,
    messages=[{"role": "user", "content": content}],
    temperature=0,
    max_tokens=128,
    response_format={"type": "json_schema", "json_schema": {"name": "fly0_grounding", "strict": True, "schema": schema}},
)
choice = completion.choices[0]
out["content"] = choice.message.content
out["grounding"] = json.loads(choice.message.content)
out["finish_reason"] = choice.finish_reason
out["usage"] = [completion.usage.prompt_tokens, completion.usage.completion_tokens, completion.usage.total_tokens]
out["model"] = completion.model

short = client.chat.completions.create(
    model=model, messages=[{"role": "user", "content": content}], temperature=0, max_tokens=5
)
out["short_finish_reason"] = short.choices[0].finish_reason


def status_of(**kwargs):
    try:
        client.chat.completions.create(**kwargs)
        return [200, ""]
    except openai.APIStatusError as e:
        body = e.body if isinstance(e.body, dict) else {}
        return [e.status_code, type(e).__name__, json.dumps(body)]


out["unknown_model"] = status_of(model="no-such-model", messages=[{"role": "user", "content": content}])
out["no_image"] = status_of(model=model, messages=[{"role": "user", "content": "fly to the car"}])
out["bad_base64"] = status_of(
    model=model,
    messages=[{"role": "user", "content": [{"type": "image_url", "image_url": {"url": "data:image/jpeg;base64,!!!"}}, {"type": "text", "text": prompt}]}],
)
print(json.dumps(out))
