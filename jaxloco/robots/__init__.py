"""Robot definitions: facts (joints, gains, default pose) and MJX model builders."""
