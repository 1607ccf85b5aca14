"""The collimation calls of :class:`app.client.Subcal` (docs/collimation.md): fit and store a model, read and list
them, the report, the command table. Units: mm, deg, C."""

from __future__ import annotations


class CollimationCalls:
    """Mixed into :class:`app.client.Subcal` (its ``_json`` and ``_request`` send the token and retry a 503)."""

    def fit_collimation(self, actuator_id: int, data: dict | str, terms: str | None = None, **csv_query) -> dict:
        """Fit and store a collimation model: ``data`` a collimation document ``{"rows": [...]}`` or CSV text
        (``columns``, ``temperature_columns`` as query); ``terms`` "1,sin_el,cos_el,T" (default) or "auto"."""
        params = {k: v for k, v in {"terms": terms, **csv_query}.items() if v is not None}
        if isinstance(data, str):
            headers = {"content-type": "text/csv"}
            return self._json(
                "POST", f"/v1/actuators/{actuator_id}/collimations", content=data, headers=headers, params=params
            )
        return self._json("POST", f"/v1/actuators/{actuator_id}/collimations", json=data, params=params)

    def collimation(self, collimation_id: int) -> dict:
        """A stored collimation model (``model``: the document)."""
        return self._json("GET", f"/v1/collimations/{collimation_id}")

    def collimations(self, actuator_id: int) -> list[dict]:
        """The actuator's collimation models, newest first (summaries)."""
        return self._json("GET", f"/v1/actuators/{actuator_id}/collimations")

    def collimation_report(self, collimation_id: int) -> str:
        """The collimation model's HTML report."""
        return self._request("GET", f"/v1/collimations/{collimation_id}/report").text

    def command_table(
        self, actuator_id: int, calibration_id: int, collimation_id: int, elevations: str, temperatures: str,
        time: str | None = None, format: str = "json",
    ) -> dict | str:  # fmt: skip
        """Leg lengths (mm) over ``elevations`` x ``temperatures`` ("15:90:5", deg and C), each with its 1-sigma:
        parsed JSON, or with ``format="csv"`` the CSV text."""
        params = {"calibration_id": calibration_id, "collimation_id": collimation_id, "elevations": elevations}
        params |= {"temperatures": temperatures, "format": format, **({"time": time} if time else {})}
        response = self._request("GET", f"/v1/actuators/{actuator_id}/command-table", params=params)
        return response.json() if format == "json" else response.text
