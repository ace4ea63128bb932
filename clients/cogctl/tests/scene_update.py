"""A decoded foxglove.SceneUpdate (as a dict) applied to a scene (entity id
-> entity), as a Foxglove panel applies it: deletions first (ALL, or by
id), then the entities, replacing those of the same id. Shared by
foxglove_client.py and mcap_reader.py."""


def apply(scene, update):
    for d in update.get("deletions", []):
        if d.get("type") == "ALL":
            scene.clear()
        else:
            scene.pop(d.get("id", ""), None)
    for e in update.get("entities", []):
        scene[e["id"]] = e
