<?xml version="1.0" encoding="utf-8"?>
<!-- cornell_box_point.xml with fitted materials replaced by phongval_phong (classic): green, red, white -->
<scene version="3.0.0">
    <path value="../../reference_scenes/public" />
    <integrator type="direct" />
    <sensor type="perspective">
        <string name="fov_axis" value="smaller" />
        <float name="near_clip" value="0.001" />
        <float name="far_clip" value="100.0" />
        <float name="focus_distance" value="1000" />
        <float name="fov" value="39.3077" />
        <transform name="to_world">
            <lookat origin="0, 0, 3.90" target="0, 0, 0" up="0, 1, 0" />
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64" />
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="256" />
            <integer name="height" value="256" />
            <rfilter type="gaussian" />
            <string name="pixel_format" value="rgb" />
            <string name="component_format" value="float32" />
        </film>
    </sensor>
    <bsdf type="phongval_phong" id="white">
        <rgb name="k_d" value="0.2819610224539287, 0.22245319949892972, 0.21212802837063027" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <bsdf type="phongval_phong" id="green">
        <rgb name="k_d" value="0.03355632878437834, 0.12031369083532238, 0.02432679138234552" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <bsdf type="phongval_phong" id="red">
        <rgb name="k_d" value="0.18145653209973694, 0.013691578892536289, 0.014123445940631961" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <emitter type="point" id="bulb">
        <point name="position" value="0.0, 0.9, 0.01" />
        <rgb name="intensity" value="2.0, 1.6, 0.8" />
    </emitter>
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90" />
            <translate value="0.0, -1.0, 0.0" />
        </transform>
        <ref id="white" />
    </shape>
    <shape type="rectangle" id="ceiling">
        <transform name="to_world">
            <rotate x="1" angle="90" />
            <translate value="0.0, 1.0, 0.0" />
        </transform>
        <ref id="white" />
    </shape>
    <shape type="rectangle" id="back">
        <transform name="to_world">
            <translate value="0.0, 0.0, -1.0" />
        </transform>
        <ref id="white" />
    </shape>
    <shape type="rectangle" id="green-wall">
        <transform name="to_world">
            <rotate y="1" angle="-90" />
            <translate value="1.0, 0.0, 0.0" />
        </transform>
        <ref id="green" />
    </shape>
    <shape type="rectangle" id="red-wall">
        <transform name="to_world">
            <rotate y="1" angle="90" />
            <translate value="-1.0, 0.0, 0.0" />
        </transform>
        <ref id="red" />
    </shape>
    <shape type="cube" id="small-box">
        <transform name="to_world">
            <scale value="0.3" />
            <rotate y="1" angle="-17" />
            <translate value="0.335, -0.7, 0.38" />
        </transform>
        <ref id="white" />
    </shape>
    <shape type="cube" id="large-box">
        <transform name="to_world">
            <scale value="0.3, 0.61, 0.3" />
            <rotate y="1" angle="18.25" />
            <translate value="-0.33, -0.4, -0.28" />
        </transform>
        <ref id="white" />
    </shape>
</scene>
