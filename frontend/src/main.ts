import "./style.css";
import { route, start } from "./app";
import { adminView } from "./views/admin";
import { modelView } from "./views/model";
import { patientView } from "./views/patient";
import { patientsView } from "./views/patients";
import { recordView } from "./views/record";
import { scanSetupView, scanView } from "./views/scan";

const ID = "([0-9a-f-]{36})";
route(/^\/patients$/, "Patients", patientsView);
route(new RegExp(`^/patients/${ID}$`), "Patient", patientView);
route(new RegExp(`^/patients/${ID}/record$`), "Record", recordView);
route(new RegExp(`^/models/${ID}$`), "Model review", modelView);
route(new RegExp(`^/models/${ID}/scan$`), "Follow-up scan", scanSetupView);
route(new RegExp(`^/scans/${ID}$`), "Scan", scanView);
route(/^\/admin$/, "Admin", adminView);
start();
